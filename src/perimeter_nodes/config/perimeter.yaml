# Parameters of the perimeter node graph, one block per node: every parameter at the value the graph
# runs it at. Written by `perimeter params --write` from the nodes' declarations (their defaults are
# the core config dataclasses'); edit a copy, or pass your own file after this one
# (`perimeter launch --params config/perimeter.yaml --params mine.yaml`: a later file wins).

mvs_depth:
  ros__parameters:
    # period of /diagnostics messages (s) [0.1, 60]
    diagnostics_period_s: 1.0
    # auto: sensor depth when the depth topic publishes, else multi-view stereo; sensor; mvs one of ['auto', 'sensor', 'mvs']
    depth_source: auto
    # largest stamp difference matched (ms) [0, 1000]
    stamp_tolerance_ms: 20.0
    # depth output
    output_topic: /perimeter/depth
    # width of the published depth (px; the colour image's aspect, at most its width): the resolution segmentation and fusion work at [16, 8192]
    fusion_width_px: 320
    # sensor depth: frames admitted while earlier ones are still being labelled and fused (0: every frame, no flow control) [0, 100]
    max_frames_in_flight: 3
    # an admitted frame whose end is not reported within this frees its slot (s) [0.05, 600]
    frame_in_flight_timeout_s: 2.0
    # auto mode: stream time to wait for a first depth image before using MVS, while the depth topic has a publisher (s) [0, 30]
    depth_grace_s: 1.0
    # auto mode: stream time without a sensor depth image after which the node falls back to multi-view stereo (until depth comes back) (s) [0.1, 600]
    depth_timeout_s: 2.0
    # tsdf_fuser's word on whether stereo depth is of use now: while it says false, keyframes get no stereo (none said: they do)
    stereo_wanted_topic: /perimeter/stereo_wanted
    # largest neighbour distance to the reference (m) [0.01, 5]
    max_translation_m: 0.3
    # largest neighbour rotation to the reference (deg) [0.1, 180]
    max_rotation_deg: 25.0
    # largest neighbour rotation when none is within max_rotation_deg (deg; 0: none) [0, 180]
    fallback_rotation_deg: 40.0
    # parallax test at this depth when none passes at the last estimate's median depth (m) [0.1, 100]
    fallback_scene_depth_m: 2.5
    # smallest neighbour baseline (m), against pose noise [0, 1]
    min_baseline_m: 0.02
    # smallest neighbour baseline / scene depth (rad of parallax) [0, 0.5]
    min_parallax: 0.012
    # neighbours per cost volume [1, 16]
    max_neighbours: 8
    # a frame is stored as a neighbour candidate after this much motion (m) [0, 1]
    store_min_translation_m: 0.01
    # or after this much rotation (deg) [0, 90]
    store_min_rotation_deg: 2.0
    # frames kept for neighbour search [2, 500]
    buffer_size: 120
    # classical: MVS image width (px; the network runs at its trained width) [32, 2048]
    mvs_working_width: 320
    # classical: nearest depth hypothesis (m) [0.05, 10]
    z_min_m: 0.4
    # classical: farthest depth hypothesis (m) [0.5, 100]
    z_max_m: 8.0
    # classical: depth hypotheses of the cost volume [8, 256]
    n_planes: 64
    # classical: half size of the cost-aggregation window (px) [0, 64]
    aggregation_radius_px: 12
    # classical: guided-filter regulariser (grey variance; larger = box filter) [0.0001, 10]
    aggregation_eps: 0.1
    # classical: local grey std (0-1) at which texture stops lowering the confidence [0.001, 1]
    texture_std_full: 0.02
    # classical: pixels below this confidence are left empty [0, 0.99]
    min_confidence: 0.07
    # classical: image noise (grey std 0-1) below which the low_noise_* values apply to that image (0: never) [0, 1]
    low_noise_sigma: 0.008
    # classical, low-noise image: min_confidence [0, 0.99]
    low_noise_min_confidence: 0.055
    # classical, low-noise image: aggregation_radius_px [0, 64]
    low_noise_aggregation_radius_px: 20
    # classical, low-noise image: aggregation_eps [0.0001, 10]
    low_noise_aggregation_eps: 0.3
    # classical, low-noise image: texture_std_full [0.001, 1]
    low_noise_texture_std_full: 0.015
    # network: pixels whose predicted log-depth error exceeds this are left empty [0.001, 1]
    max_log_error: 0.2
    # previous MVS depth maps a new one is checked against [1, 20]
    consistency_history: 3
    # largest relative depth difference that confirms a pixel [0.001, 0.5]
    consistency_max_relative_difference: 0.05
    # previous depth maps that must confirm a pixel [1, 20]
    consistency_min_agreeing: 1
    # classical (no weights) or network (the MVDepthNet of models/) one of ['network', 'classical'] (runtime)
    mvs_method: classical
    # network: depth model in models/ (runtime)
    model_name: mvdepthnet
    # a new MVS keyframe after this much motion (m) [0, 5]
    keyframe_min_translation_m: 0.05
    # or after this much rotation (deg) [0, 180]
    keyframe_min_rotation_deg: 3.0
    # CPU threads of the cost volume and network (read on configure) [1, 64] (runtime)
    torch_threads: 1
    # frame id that poses must be expressed in
    world_frame: map
    # reliability of camera subscriptions one of ['best_effort', 'reliable']
    sensor_qos_reliability: best_effort
    # queue depth of camera subscriptions [1, 1000]
    sensor_qos_depth: 5
    # sensor_msgs/CameraInfo topic
    camera_info_topic: /camera/camera_info
    # topic: the pose_topic; tf: /tf and /tf_static from world_frame to the camera frame one of ['topic', 'tf']
    pose_source: topic
    # the camera (optical frame) pose in world_frame
    pose_topic: /camera/pose
    # the pose topic's type (Odometry: of the camera's frame) one of ['PoseStamped', 'PoseWithCovarianceStamped', 'Odometry']
    pose_type: PoseStamped
    # sensor_msgs/Image colour topic
    image_topic: /camera/image_raw
    # sensor_msgs/CompressedImage colour topic
    compressed_image_topic: /camera/image_raw/compressed
    # depth image topic (32FC1 m or 16UC1 mm)
    depth_topic: /camera/depth/image_raw
    # QoS of any publisher or subscription, read at start (docs/operations.md "QoS"), e.g. this output's defaults:
    # qos_overrides:
    #   /perimeter/depth:
    #     publisher: {reliability: reliable, durability: transient_local, history: keep_last, depth: 10}

wall_seg:
  ros__parameters:
    # period of /diagnostics messages (s) [0.1, 60]
    diagnostics_period_s: 1.0
    # |n_z| below which a surface is vertical (wall) [0, 1]
    vertical_max_abs_nz: 0.26
    # |n_z| above which a surface is horizontal [0, 1]
    horizontal_min_abs_nz: 0.9
    # walls start this far above the floor (m) [0, 2]
    wall_min_height_m: 0.15
    # auto (the network alone while the camera publishes no depth, else geometric), geometric, gated (network gated by geometry with camera depth), network (the network alone), all_wall (every depth pixel: the ablation) one of ['auto', 'geometric', 'gated', 'network', 'all_wall']
    segmenter: auto
    # segmentation model in models/ (runtime)
    model_name: pspnet_r18
    # auto: the camera's own depth topic (no publisher: RGB-only)
    camera_depth_topic: /camera/depth/image_raw
    # CPU threads of the network (read on configure) [1, 64] (runtime)
    torch_threads: 1
    # largest stamp difference matched (ms) [0, 1000]
    stamp_tolerance_ms: 20.0
    # labels output
    output_topic: /perimeter/labels
    # frame id that poses must be expressed in
    world_frame: map
    # reliability of camera subscriptions one of ['best_effort', 'reliable']
    sensor_qos_reliability: best_effort
    # queue depth of camera subscriptions [1, 1000]
    sensor_qos_depth: 5
    # sensor_msgs/CameraInfo topic
    camera_info_topic: /camera/camera_info
    # topic: the pose_topic; tf: /tf and /tf_static from world_frame to the camera frame one of ['topic', 'tf']
    pose_source: topic
    # the camera (optical frame) pose in world_frame
    pose_topic: /camera/pose
    # the pose topic's type (Odometry: of the camera's frame) one of ['PoseStamped', 'PoseWithCovarianceStamped', 'Odometry']
    pose_type: PoseStamped
    # sensor_msgs/Image colour topic
    image_topic: /camera/image_raw
    # sensor_msgs/CompressedImage colour topic
    compressed_image_topic: /camera/image_raw/compressed
    # depth image topic (32FC1 m or 16UC1 mm)
    input_depth_topic: /perimeter/depth
    # QoS of any publisher or subscription, read at start (docs/operations.md "QoS"), e.g. this output's defaults:
    # qos_overrides:
    #   /perimeter/labels:
    #     publisher: {reliability: reliable, durability: transient_local, history: keep_last, depth: 10}

tsdf_fuser:
  ros__parameters:
    # period of /diagnostics messages (s) [0.1, 60]
    diagnostics_period_s: 1.0
    # fuse each labelled frame as a virtual laser scan of the wall contacts on the floor plane: auto (while the camera publishes no depth), on, off one of ['auto', 'on', 'off']
    floor_scan: auto
    # fill wall pixels from the floor and ceiling contacts: auto (while the camera publishes no depth), on, off one of ['auto', 'on', 'off']
    wall_completion: auto
    # height of the floor in the world frame (m): 0 for a robot's map on the floor, what a headset's SLAM reports; NaN: measure it from stereo depth of the floor. A change takes effect at the next frame (the stored floor scans are re-fused) (runtime)
    floor_z_m: .nan
    # RGB-only: publish the TSDF (stereo) wall points with the floor scan's walls once it has some (default: the floor scan's alone)
    floor_scan_with_stereo_walls: false
    # TSDF voxel edge (m) [0.005, 0.5]
    voxel_size_m: 0.04
    # SDF truncation distance (m) [0.01, 2]
    truncation_m: 0.12
    # depth beyond this is not fused (m) [0.5, 50]
    max_depth_m: 6.0
    # depth below this is not fused (m) [0, 5]
    min_depth_m: 0.3
    # keyframes kept for rebuilds and saves (oldest dropped beyond) [1, 100000]
    max_keyframes: 400
    # a keyframe this close to a stored one replaces it (m) [0, 5]
    keyframe_replace_translation_m: 0.05
    # ... and turned at most this much (deg) [0, 180]
    keyframe_replace_rotation_deg: 5.0
    # a pose moving more than this between two frames is checked for a map correction (m) [0.01, 100]
    pose_jump_translation_m: 0.25
    # ... or turning more than this (deg) [0.1, 180]
    pose_jump_rotation_deg: 10.0
    # ... within this much stream time (s) [0.001, 10]
    pose_jump_window_s: 0.5
    # the thresholds grow to this times the motion the recent camera speed predicts over the gap [0, 100]
    pose_jump_speed_factor: 1.0
    # a suspected correction the map cannot confirm within this much stream time is dropped (s) [0, 60]
    pose_jump_verify_window_s: 2.0
    # apply verified map-frame corrections (move the keyframes, rebuild the TSDF)
    pose_jump_rebuild: true
    # cell edge of the floor-scan wall grid (m) [0.01, 0.5]
    floor_scan_cell_m: 0.05
    # floor contacts farther than this are not used as walls (m) [0.5, 50]
    floor_scan_max_range_m: 8.0
    # wall evidence a floor-scan cell needs (readings, weighted by range error) [0.01, 1000]
    floor_scan_min_wall_weight: 2.0
    # frames of readings kept to re-fuse the grid when the floor height or the map frame changes [1, 100000]
    floor_scan_max_scans: 4000
    # a gap in a wall at most this wide, the wall running on in line on both sides, is a doorway: what is seen only through it is not a wall of the room (m; 0: off) [0, 5]
    floor_scan_doorway_max_m: 1.2
    # auto: the camera's own depth topic (no publisher: RGB-only)
    camera_depth_topic: /camera/depth/image_raw
    # largest stamp difference matched (ms) [0, 1000]
    stamp_tolerance_ms: 20.0
    # frame of the published wall points
    world_frame: map
    # wall point cloud output
    output_topic: /perimeter/wall_points
    # camera centres of the fused keyframes, published with each wall cloud
    viewpoints_topic: /perimeter/viewpoints
    # labels input
    labels_topic: /perimeter/labels
    # whether the fusion has use for stereo depth now (latched Bool, read by mvs_depth)
    stereo_wanted_topic: /perimeter/stereo_wanted
    # period of wall-point publication (s) [0.05, 60]
    publish_period_s: 1.0
    # reliability of camera subscriptions one of ['best_effort', 'reliable']
    sensor_qos_reliability: best_effort
    # queue depth of camera subscriptions [1, 1000]
    sensor_qos_depth: 5
    # sensor_msgs/CameraInfo topic
    camera_info_topic: /camera/camera_info
    # topic: the pose_topic; tf: /tf and /tf_static from world_frame to the camera frame one of ['topic', 'tf']
    pose_source: topic
    # the camera (optical frame) pose in world_frame
    pose_topic: /camera/pose
    # the pose topic's type (Odometry: of the camera's frame) one of ['PoseStamped', 'PoseWithCovarianceStamped', 'Odometry']
    pose_type: PoseStamped
    # depth image topic (32FC1 m or 16UC1 mm)
    input_depth_topic: /perimeter/depth
    # folder of the saved state (~/save, ~/load, autosave, load_on_start)
    state_dir: ~/.perimeter/state
    # load the saved state when the node starts (continue where it stopped)
    load_on_start: false
    # save the state this often when it changed (s; 0: off) [0, 3600]
    autosave_period_s: 0.0
    # QoS of any publisher or subscription, read at start (docs/operations.md "QoS"), e.g. this output's defaults:
    # qos_overrides:
    #   /perimeter/wall_points:
    #     publisher: {reliability: reliable, durability: transient_local, history: keep_last, depth: 1}

perimeter_estimator:
  ros__parameters:
    # period of /diagnostics messages (s) [0.1, 60]
    diagnostics_period_s: 1.0
    # bottom of the wall band above the floor (m) [0, 5]
    z_min_m: 0.1
    # top of the wall band above the floor (m) [0, 10]
    z_max_m: 2.5
    # 2D grid of the culling downsampling (m) [0.005, 0.5]
    voxel_m: 0.03
    # alpha of the alpha shape: triangles with circumradius > 1/alpha dropped (1/m) [0.01, 10]
    alpha_per_m: 0.5
    # second, finer alpha letting the outside into bays and notches (1/m; 0: off, the paper) [0, 20]
    alpha_fine_per_m: 1.5
    # points farther than this from the outer contour are culled (m) [0.01, 5]
    d_cull_m: 0.5
    # points kept after culling (exactly) [16, 100000]; default 1280, here 2560: the sparse walls of RGB-only clouds need more points than the paper's 1280 (docs/benchmarks.md); the shipped ClusterNet was trained at 1280
    n_points: 2560
    # clustering trials on different subsamples; the most agreed polygon wins [1, 50]
    n_trials: 9
    # alpha-shape culling of internal walls on/off
    use_culling: true
    # wall clusterer: ransac or clusternet
    clusterer: ransac
    # merge walls whose normals differ by less than this (deg) [0.1, 89.9]
    theta_merge_deg: 30.0
    # merge walls whose point-to-line error is below this (m) [0.01, 2]
    e_merge_m: 0.3
    # a parallel overlapping wall closer than this to a larger one is dropped (m) [0, 3]
    shadow_m: 0.8
    # a wall ending within this of the middle of another is a stub (m) [0, 2]
    stub_touch_m: 0.2
    # how far from the other wall's ends such a stub must end (m) [0, 2]
    stub_margin_m: 0.3
    # points farther than this from a wall line are left out of its refit (m) [0.01, 1]
    trim_m: 0.1
    # wall tour through wall endpoints or through cluster medians (the paper) one of ['endpoints', 'medians']
    tour_through: endpoints
    # auto, manhattan, common_angles or free one of ['auto', 'manhattan', 'common_angles', 'free']
    orientation: auto
    # auto mode always snaps walls this close to a snapping angle (deg) [0, 45]
    auto_snap_min_deg: 1.0
    # auto mode snaps walls this close to a snapping angle (deg) [0, 45]
    auto_snap_deg: 5.0
    # consecutive walls closer to parallel get an orthogonal joint (deg) [0, 44.9]
    parallel_deg: 10.0
    # distance of the points counted as support of an edge (m) [0.01, 1]
    support_band_m: 0.15
    # a corner turning by less than this, within support_band_m of the line through its neighbours, is dropped (deg; 0: off) [0, 89.9]
    straight_deg: 20.0
    # weak edges move out until the camera centres are this far inside (m; 0: off) [0, 3]
    viewpoint_clearance_m: 0.3
    # an edge covered by its points over less than this fraction of its length is weak [0, 1]
    weak_edge_cover: 0.5
    # a measured edge moves too with this many 10 cm viewpoint cells beyond it (0: never) [0, 100000]
    min_views_beyond_wall: 10
    # a wall cluster whose points stay below this height above the floor is furniture, where the cameras stood higher (m; 0: off) [0, 5]
    furniture_top_m: 1.0
    # an outline part farther than this from every wall point and camera position opens the room (m; 0: always closed) [0, 20]
    open_beyond_m: 1.0
    # an open room's outline is cut back to this distance from the observations (m) [0.01, 5]
    open_margin_m: 0.4
    # republish only when a corner moved more than this (m) [0, 1]
    change_tolerance_m: 0.02
    # frame of the polygon
    world_frame: map
    # polygon output
    polygon_topic: /perimeter/polygon
    # markers output
    markers_topic: /perimeter/markers
    # occupancy grid output
    grid_topic: /perimeter/grid
    # Nav2 keepout filter mask: outside the perimeter occupied, inside free
    keepout_topic: /perimeter/keepout_mask
    # wall points
    input_topic: /perimeter/wall_points
    # camera centres of the fused keyframes
    viewpoints_topic: /perimeter/viewpoints
    # rooms output (one PolygonInstanceStamped each)
    rooms_topic: /perimeter/rooms
    # raster cell of the room split (m) [0.01, 0.2]
    rooms_cell_m: 0.04
    # the room split reads the wall points this far below the wall top, above doors, windows and furniture (m) [0.05, 1.5]
    rooms_lintel_band_m: 0.35
    # the two faces of a wall are at most this far apart (m) [0.05, 0.6]
    rooms_max_wall_thickness_m: 0.25
    # a free region smaller than this is not a room (m^2) [0, 50]
    rooms_min_room_m2: 0.5
    # a free region narrower than this everywhere is not a room (m) [0.05, 5]
    rooms_min_room_width_m: 0.4
    # a doorway or passage is a gap between two walls at least this long (m) [0.05, 5]
    rooms_min_jamb_m: 0.35
    # a gap from the floor at least this high is a door (m) [0.5, 3]
    rooms_door_min_height_m: 1.7
    # a window is at least this wide and this high (m) [0.05, 3]
    rooms_window_min_width_m: 0.3
    # a wall face is fitted to the points this close to it (m) [0.01, 0.3]
    rooms_face_band_m: 0.05
    # the cloud is a camera scan of wall-labelled points, which may miss the wall tops: walls seen over 1.25 m of height count wherever their tops are missing (off: only where no wall top is seen within 1 m, as furniture in a cloud is no wall); default false, here true: the fuser's wall points are a camera scan of wall-labelled surfaces, whose wall tops may not have been seen
    rooms_scan: true
    # at most one room split per this period (s; 0: no rooms) [0, 600]
    rooms_period_s: 2.0
    # cell size of /perimeter/grid (m) [0.01, 1]
    grid_resolution_m: 0.05
    # thickness of the occupied wall cells (m) [0.01, 1]
    grid_wall_thickness_m: 0.15
    # walls that barely moved and grew little keep their place
    hold_walls: true
    # a wall line this close to the previous one is the same wall (m) [0, 1]
    hold_offset_m: 0.05
    # ... and this close in angle (deg) [0, 44]
    hold_angle_deg: 1.5
    # hold it while its observed length grew by less than this fraction since its last fit [0, 10]
    hold_growth: 0.15
    # wall points within this of a corner are its support (m) [0.01, 2]
    corner_radius_m: 0.3
    # at most one estimate per this period (s; 0: one per wall-point cloud) [0, 60]
    publish_period_s: 0.0
    # folder of the saved state (~/save, ~/load, autosave, load_on_start)
    state_dir: ~/.perimeter/state
    # load the saved state when the node starts (continue where it stopped)
    load_on_start: false
    # save the state this often when it changed (s; 0: off) [0, 3600]
    autosave_period_s: 0.0
    # QoS of any publisher or subscription, read at start (docs/operations.md "QoS"), e.g. this output's defaults:
    # qos_overrides:
    #   /perimeter/polygon:
    #     publisher: {reliability: reliable, durability: transient_local, history: keep_last, depth: 1}
