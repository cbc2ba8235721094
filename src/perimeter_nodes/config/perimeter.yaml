# Parameters of the perimeter node graph: one block per node. Every topic is a parameter.
mvs_depth:
  ros__parameters:
    depth_source: auto            # auto | sensor | mvs
    depth_timeout_s: 2.0          # auto: sensor depth silent this long (stream time): multi-view stereo until it returns
    fusion_width_px: 320          # published depth width: what segmentation and fusion work at (colour aspect)
    max_frames_in_flight: 3       # sensor depth: frames labelled and fused at once; newer ones wait, the rest skipped (0: all)
    frame_in_flight_timeout_s: 2.0
    mvs_method: classical         # classical | network (models/<model_name>.pt; falls back to classical)
    model_name: mvdepthnet
    max_log_error: 0.2            # network: pixels predicted worse than this log-depth error stay empty
    # classical thresholds (docs/pipeline.md "The image noise decides the classical thresholds"), for a noisy image:
    min_confidence: 0.07
    aggregation_radius_px: 12
    aggregation_eps: 0.1
    texture_std_full: 0.02
    # and for an image whose noise (grey std 0-1) is below low_noise_sigma (0: never):
    low_noise_sigma: 0.008
    low_noise_min_confidence: 0.055
    low_noise_aggregation_radius_px: 20
    low_noise_aggregation_eps: 0.3
    low_noise_texture_std_full: 0.015
    stamp_tolerance_ms: 20.0
    image_topic: /camera/image_raw
    compressed_image_topic: /camera/image_raw/compressed
    camera_info_topic: /camera/camera_info
    pose_topic: /camera/pose
    depth_topic: /camera/depth/image_raw
    output_topic: /perimeter/depth
    sensor_qos_reliability: best_effort
    sensor_qos_depth: 5
    # QoS of any publisher or subscription, read at start (docs/operations.md "QoS"), e.g. this output's defaults:
    # qos_overrides:
    #   /perimeter/depth:
    #     publisher: {reliability: reliable, durability: transient_local, history: keep_last, depth: 10}

wall_seg:
  ros__parameters:
    stamp_tolerance_ms: 20.0
    segmenter: auto               # auto (gated for a camera without depth, else geometric) | geometric | gated (PSPNet of models/ gated by geometry)
    camera_depth_topic: /camera/depth/image_raw  # auto: no publisher here means an RGB-only camera
    model_name: pspnet_r18
    vertical_max_abs_nz: 0.26
    horizontal_min_abs_nz: 0.9
    wall_min_height_m: 0.15
    input_depth_topic: /perimeter/depth
    camera_info_topic: /camera/camera_info
    pose_topic: /camera/pose
    output_topic: /perimeter/labels
    sensor_qos_reliability: best_effort
    sensor_qos_depth: 5
    # QoS of any publisher or subscription, read at start (docs/operations.md "QoS"), e.g. this output's defaults:
    # qos_overrides:
    #   /perimeter/labels:
    #     publisher: {reliability: reliable, durability: transient_local, history: keep_last, depth: 10}

tsdf_fuser:
  ros__parameters:
    stamp_tolerance_ms: 20.0
    voxel_size_m: 0.04
    truncation_m: 0.12
    max_depth_m: 6.0
    min_depth_m: 0.3
    wall_completion: auto         # auto (while the camera publishes no depth) | 'on' | 'off' (quoted: YAML reads bare on/off as booleans): wall depth from floor/ceiling contacts
    floor_scan: auto              # auto (while the camera publishes no depth) | 'on' | 'off' (quoted): each labelled frame as a virtual laser scan on the floor
    floor_z_m: .nan               # the floor's height in the world frame (m): 0 for a robot's map on the floor; .nan: measured from stereo
    floor_scan_cell_m: 0.05
    floor_scan_max_range_m: 8.0
    floor_scan_min_wall_weight: 2.0
    floor_scan_max_scans: 4000
    floor_scan_with_stereo_walls: false  # RGB-only: also publish the stereo TSDF walls (measured worse)
    camera_depth_topic: /camera/depth/image_raw  # auto: no publisher here means an RGB-only camera
    publish_period_s: 1.0
    input_depth_topic: /perimeter/depth
    labels_topic: /perimeter/labels
    camera_info_topic: /camera/camera_info
    pose_topic: /camera/pose
    output_topic: /perimeter/wall_points
    viewpoints_topic: /perimeter/viewpoints  # camera centres of the stored keyframes, with each cloud
    world_frame: map
    sensor_qos_reliability: best_effort
    sensor_qos_depth: 5
    max_keyframes: 400                    # keyframes kept for rebuilds and saves (oldest dropped beyond)
    keyframe_replace_translation_m: 0.05  # a keyframe within 5 cm and 5 deg of a stored one replaces it
    keyframe_replace_rotation_deg: 5.0
    pose_jump_rebuild: true               # a verified map-frame correction moves the keyframes, rebuilds the TSDF
    pose_jump_translation_m: 0.25         # a pose step beyond these raises a suspicion; the depth decides
    pose_jump_rotation_deg: 10.0
    pose_jump_window_s: 0.5
    pose_jump_speed_factor: 1.0           # thresholds >= the motion the recent speed predicts
    pose_jump_verify_window_s: 2.0
    state_dir: ~/.perimeter/state         # ~/save, ~/load, autosave write and read <state_dir>/tsdf_fuser.npz
    load_on_start: false                  # true: a restarted node continues from the saved map
    autosave_period_s: 0.0                # > 0: save the map this often when it changed
    # QoS of any publisher or subscription, read at start (docs/operations.md "QoS"), e.g. this output's defaults:
    # qos_overrides:
    #   /perimeter/wall_points:
    #     publisher: {reliability: reliable, durability: transient_local, history: keep_last, depth: 1}

perimeter_estimator:
  ros__parameters:
    input_topic: /perimeter/wall_points
    viewpoints_topic: /perimeter/viewpoints
    polygon_topic: /perimeter/polygon
    markers_topic: /perimeter/markers
    world_frame: map
    change_tolerance_m: 0.02
    alpha_per_m: 0.5
    d_cull_m: 0.5
    n_points: 2560                        # paper: 1280; sparse walls of RGB-only clouds need more (docs/pipeline.md); clusternet: 1280
    n_trials: 9                           # subsample-and-cluster trials; the polygon most agreed on wins
    use_culling: true
    clusterer: ransac
    orientation: auto
    theta_merge_deg: 30.0
    e_merge_m: 0.3
    viewpoint_clearance_m: 0.3            # a wall the points miss lies at least this beyond the camera path (0: off)
    weak_edge_cover: 0.5                  # edges covered by points over less than this fraction may move for it
    min_views_beyond_wall: 10             # a measured edge moves too when a metre of the camera path lies beyond it
    open_beyond_m: 1.0                    # outline farther than this from wall points and camera path: the room is open
    open_margin_m: 0.4                    # ... and its outline is cut back to this from them (open edges)
    publish_period_s: 0.0                 # at most one estimate per period (0: one per wall-point cloud)
    hold_walls: true                      # walls that barely moved and grew little keep their place
    hold_offset_m: 0.05
    hold_angle_deg: 1.5
    hold_growth: 0.15
    corner_radius_m: 0.3
    state_dir: ~/.perimeter/state         # <state_dir>/perimeter_estimator.json
    load_on_start: false
    autosave_period_s: 0.0
    # QoS of any publisher or subscription, read at start (docs/operations.md "QoS"), e.g. this output's defaults:
    # qos_overrides:
    #   /perimeter/polygon:
    #     publisher: {reliability: reliable, durability: transient_local, history: keep_last, depth: 1}
