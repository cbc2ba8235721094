"""Synthetic scene and renderer: geometry, depth convention, labels, openings, textures."""
import numpy as np
import pytest
import shapely
from shapely.geometry import Point, Polygon

from perimeter_nodes.core.errors import InputError
from perimeter_nodes.core.synthetic.materials import TEXTURE_SIZE, build_texture_pyramid, paint, periodic_noise
from perimeter_nodes.core.synthetic.mesh import LABEL_CEILING, LABEL_FLOOR, LABEL_OTHER, LABEL_WALL, NO_EDGE
from perimeter_nodes.core.synthetic.render import cast_view, render
from perimeter_nodes.core.synthetic.rooms import FLOORPLAN_KINDS, FloorPlan, Opening, sample_floorplan
from perimeter_nodes.core.synthetic.scene import (HALL_DEPTH_RANGE_M, SKIRTING_DEPTH_RANGE_M, WALL_THICKNESS_RANGE_M,
                                                  build_scene)
from perimeter_nodes.core.types import Intrinsics

BOX_N2 = np.array([[0.0, 0.0], [6.0, 0.0], [6.0, 4.0], [0.0, 4.0]])
HEIGHT_M = 2.5
WINDOW = Opening(edge_index=1, start_m=1.0, width_m=1.0, z_bottom_m=1.0, z_top_m=2.0, kind='window')


def _intrinsics(width=64, height=48, hfov_deg=65.0):
    f = 0.5 * width / np.tan(np.radians(hfov_deg) / 2)
    return Intrinsics(f, f, (width - 1) / 2, (height - 1) / 2, width, height)


def _look(position_3, forward_3, up_3=(0.0, 0.0, 1.0)):
    """world_T_cam of an optical frame at position_3 looking along forward_3."""
    forward_3 = np.asarray(forward_3, float) / np.linalg.norm(forward_3)
    right_3 = np.cross(forward_3, up_3)
    right_3 /= np.linalg.norm(right_3)
    world_T_cam = np.eye(4)
    world_T_cam[:3, :3] = np.column_stack([right_3, np.cross(forward_3, right_3), forward_3])
    world_T_cam[:3, 3] = position_3
    return world_T_cam


@pytest.fixture(scope='module')
def box_scene():
    plan = FloorPlan(BOX_N2, HEIGHT_M, 'rectangle', (WINDOW,))
    return build_scene(plan, np.random.default_rng(0), clutter=False)


def test_depth_is_z_depth_of_a_wall_facing_the_camera(box_scene):
    view = render(box_scene, _intrinsics(), _look([3.0, 2.5, 1.5], [0, 1, 0]))   # wall y = 4 is 1.5 m ahead
    wall_hw = view.labels_hw == LABEL_WALL
    assert wall_hw[20:28].all()                      # the middle rows are all wall
    assert np.allclose(view.depth_hw[wall_hw], 1.5, atol=1e-4)   # a plane parallel to the image: constant z
    assert np.allclose(view.normals_hw3[wall_hw], [0.0, -1.0, 0.0], atol=1e-6)
    assert view.depth_hw.dtype == np.float32 and view.rgb_hw3.dtype == np.uint8
    assert view.labels_hw.dtype == np.uint8 and view.normals_hw3.shape == (48, 64, 3)


def test_floor_below_and_ceiling_above(box_scene):
    intrinsics = _intrinsics()
    down = render(box_scene, intrinsics, _look([2.0, 2.0, 1.5], [0, 0, -1], up_3=(0, 1, 0)))
    assert (down.labels_hw == LABEL_FLOOR).all()
    assert np.allclose(down.depth_hw, 1.5, atol=1e-4)
    assert np.allclose(down.normals_hw3, [0.0, 0.0, 1.0], atol=1e-6)
    up = render(box_scene, intrinsics, _look([2.0, 2.0, 1.5], [0, 0, 1], up_3=(0, 1, 0)))
    assert (up.labels_hw == LABEL_CEILING).all()
    assert np.allclose(up.depth_hw, HEIGHT_M - 1.5, atol=1e-4)
    pitched = render(box_scene, intrinsics, _look([3.0, 0.5, 1.5], [0, 1, -1.0]))
    assert (pitched.labels_hw[-1] == LABEL_FLOOR).all() and (pitched.labels_hw[0] == LABEL_WALL).all()


def test_rays_pass_through_a_window_and_hit_the_wall_beside_it(box_scene):
    intrinsics = _intrinsics()
    world_T_cam = _look([3.0, 1.5, 1.5], [1, 0, 0])        # wall x = 6; the window spans y 1-2, z 1-2
    view = render(box_scene, intrinsics, world_T_cam)
    cam_T_world = np.linalg.inv(world_T_cam)

    def pixel(point_3):
        p_3 = cam_T_world[:3, :3] @ point_3 + cam_T_world[:3, 3]
        u, v = intrinsics.fx * p_3[0] / p_3[2] + intrinsics.cx, intrinsics.fy * p_3[1] / p_3[2] + intrinsics.cy
        return int(round(v)), int(round(u))

    inside_window = pixel(np.array([6.0, 1.5, 1.5]))
    beside_window = pixel(np.array([6.0, 2.6, 1.5]))
    assert view.labels_hw[inside_window] == LABEL_OTHER
    assert view.depth_hw[inside_window] > 10.0             # the outdoor backdrop
    assert view.labels_hw[beside_window] == LABEL_WALL
    assert view.depth_hw[beside_window] == pytest.approx(3.0, abs=1e-4)


def test_exterior_edges_of_triangles(box_scene):
    surfaces = box_scene.surfaces
    walls = surfaces.exterior_edge_t != NO_EDGE
    assert set(np.unique(surfaces.exterior_edge_t[walls])) == {0, 1, 2, 3}
    assert (surfaces.labels_t[walls] == LABEL_WALL).all()
    hits = cast_view(box_scene, _intrinsics(), _look([3.0, 2.0, 1.5], [-1, 0, 0]))   # faces edge 3 (x = 0)
    edges_hw = surfaces.exterior_edge_t[hits.triangle_hw]
    assert (edges_hw[20:28] == 3).all()


@pytest.mark.parametrize('kind', FLOORPLAN_KINDS)
def test_cluttered_scenes_keep_furniture_inside_and_clear_of_each_other(kind):
    plan = sample_floorplan(np.random.default_rng(11), kind)
    scene = build_scene(plan, np.random.default_rng(12))
    room = Polygon(plan.polygon_n2)
    footprints = [Polygon(f) for f in scene.furniture_footprints_m2]
    assert len(footprints) >= (0 if kind == 'small' else 1)          # a closet may be bare
    for i, footprint in enumerate(footprints):
        assert room.contains(footprint)
        assert all(not footprint.intersects(other) for other in footprints[i + 1:])
    labels = set(np.unique(scene.surfaces.labels_t))
    assert {LABEL_FLOOR, LABEL_WALL, LABEL_CEILING} <= labels <= {LABEL_OTHER, LABEL_FLOOR, LABEL_WALL, LABEL_CEILING}
    assert LABEL_OTHER in labels or not footprints
    # every floor triangle lies inside the room, or outside it in a hall beyond a door
    for triangle_33 in scene.surfaces.vertices_t33[scene.surfaces.labels_t == LABEL_FLOOR]:
        part = Polygon(triangle_33[:, :2])
        assert room.buffer(1e-6).contains(part) or part.intersection(room).area < 1e-6


def test_scene_is_deterministic():
    plan = sample_floorplan(np.random.default_rng(5), 'two_rooms')
    a = build_scene(plan, np.random.default_rng(6))
    b = build_scene(plan, np.random.default_rng(6))
    assert np.array_equal(a.surfaces.vertices_t33, b.surfaces.vertices_t33)
    assert np.array_equal(a.textures.texels_3n, b.textures.texels_3n)
    world_T_cam = _look([*Polygon(plan.polygon_n2).representative_point().coords[0], 1.5], [1, 1, 0])
    assert np.array_equal(render(a, _intrinsics(), world_T_cam).rgb_hw3, render(b, _intrinsics(), world_T_cam).rgb_hw3)


def test_rendered_rooms_have_texture_and_plausible_brightness(box_scene):
    view = render(box_scene, _intrinsics(160, 120), _look([1.0, 1.0, 1.5], [1, 1, -0.3]), noise=False)
    luma_hw = view.rgb_hw3.astype(float).mean(axis=2)
    assert 40 < luma_hw.mean() < 220
    assert luma_hw.std() > 3


def test_noise_is_seeded():
    plan = FloorPlan(BOX_N2, HEIGHT_M, 'rectangle')
    scene = build_scene(plan, np.random.default_rng(0), clutter=False)
    world_T_cam = _look([3.0, 2.0, 1.5], [0, 1, 0])
    a = render(scene, _intrinsics(), world_T_cam, np.random.default_rng(1)).rgb_hw3
    b = render(scene, _intrinsics(), world_T_cam, np.random.default_rng(1)).rgb_hw3
    c = render(scene, _intrinsics(), world_T_cam, np.random.default_rng(2)).rgb_hw3
    clean = render(scene, _intrinsics(), world_T_cam, noise=False).rgb_hw3
    assert np.array_equal(a, b) and not np.array_equal(a, c) and not np.array_equal(a, clean)


def test_bad_pose_is_rejected(box_scene):
    with pytest.raises(InputError, match='4x4'):
        render(box_scene, _intrinsics(), np.eye(3))


def test_textures_tile_seamlessly_and_paint_is_nearly_plain():
    noise_tt = periodic_noise(np.random.default_rng(0), beta=1.5)
    inner_step = np.abs(np.diff(noise_tt, axis=1)).mean()
    wrap_step = np.abs(noise_tt[:, 0] - noise_tt[:, -1]).mean()
    assert wrap_step < 2 * inner_step
    material = paint(np.random.default_rng(0), np.array([0.8, 0.8, 0.75]))
    albedo_tt3 = material.albedo_tt3
    assert albedo_tt3.shape == (TEXTURE_SIZE, TEXTURE_SIZE, 3)
    assert (albedo_tt3.std(axis=(0, 1)) / albedo_tt3.mean(axis=(0, 1))).max() < 0.1
    pyramid = build_texture_pyramid((material, material), n_levels=3)
    assert pyramid.offsets_ml.shape == (2, 3)
    level1 = pyramid.texels_3n[:, pyramid.offsets_ml[0, 1]:pyramid.offsets_ml[0, 2]]
    assert level1.shape[1] == (TEXTURE_SIZE // 2) ** 2
    assert np.allclose(level1[:, 0], albedo_tt3[:2, :2].reshape(-1, 3).mean(axis=0), atol=1e-6)


def test_partition_doorway_is_open_below_its_lintel():
    plan = sample_floorplan(np.random.default_rng(4), 'two_rooms')
    scene = build_scene(plan, np.random.default_rng(4), clutter=False)
    (_, gap_start_2), (gap_end_2, _) = plan.interior_walls_k22
    centre_2 = 0.5 * (gap_start_2 + gap_end_2)
    along_2 = (gap_end_2 - gap_start_2) / np.linalg.norm(gap_end_2 - gap_start_2)
    normal_2 = np.array([-along_2[1], along_2[0]])
    intrinsics = _intrinsics(9, 9)
    for side in (1.0, -1.0):
        eye_2 = centre_2 - side * 1.0 * normal_2
        forward_3 = [*(side * normal_2), 0.0]
        through = cast_view(scene, intrinsics, _look([*eye_2, 1.0], forward_3))
        assert through.depth_hw[4, 4] > 1.2                 # the doorway lets the ray into the other room
        lintel = cast_view(scene, intrinsics, _look([*eye_2, 2.2], forward_3))
        assert lintel.depth_hw[4, 4] == pytest.approx(1.0 - 0.05, abs=1e-4)   # 10 cm slab centred on the line
        assert scene.surfaces.labels_t[lintel.triangle_hw[4, 4]] == LABEL_WALL


def test_skirting_boards_stand_at_the_wall_foot_in_most_rooms_and_not_across_doors():
    door = Opening(edge_index=0, start_m=2.0, width_m=1.0, z_bottom_m=0.0, z_top_m=2.1, kind='door')
    plan = FloorPlan(BOX_N2, HEIGHT_M, 'rectangle', (door,))
    intrinsics = _intrinsics(9, 9)
    with_skirting = 0
    for seed in range(12):
        scene = build_scene(plan, np.random.default_rng(seed), clutter=False)
        foot = cast_view(scene, intrinsics, _look([3.0, 2.0, 0.03], [-1, 0, 0]))     # the foot of edge 3 (x = 0)
        assert scene.surfaces.labels_t[foot.triangle_hw[4, 4]] == LABEL_WALL
        depth_m = float(foot.depth_hw[4, 4])
        assert 3.0 - SKIRTING_DEPTH_RANGE_M[1] - 1e-4 <= depth_m <= 3.0 + 1e-4
        with_skirting += depth_m < 3.0 - 1e-3
        through_door = cast_view(scene, intrinsics, _look([2.5, 2.0, 0.03], [0, -1, 0]))
        assert through_door.depth_hw[4, 4] > 2.5        # the board breaks at the door
    assert 6 <= with_skirting <= 11


def test_most_doors_open_onto_a_hall_whose_floor_is_floor_but_not_the_rooms():
    """Seen through a door, a hall's floor is labelled floor and its walls wall, as in a home, while
    the room's layout (the empty room's floor) stops at the door; other doors open onto the outdoors."""
    from perimeter_nodes.core.synthetic.render import empty_floor_mask
    door = Opening(edge_index=0, start_m=2.0, width_m=1.0, z_bottom_m=0.0, z_top_m=2.1, kind='door')
    plan = FloorPlan(BOX_N2, HEIGHT_M, 'rectangle', (door,))
    intrinsics = _intrinsics(9, 9, hfov_deg=5.0)
    # a ray out through the door onto the floor just beyond the thickest wall, and one level through it
    down_T = _look([2.5, 1.0, 1.4], [0.0, -1.0 - WALL_THICKNESS_RANGE_M[1] - 0.1, -1.4])
    level_T = _look([2.5, 1.0, 1.0], [0.0, -1.0, 0.0])
    halls = 0
    for seed in range(20):
        scene = build_scene(plan, np.random.default_rng(seed), clutter=False)
        down, level = render(scene, intrinsics, down_T), render(scene, intrinsics, level_T)
        assert not empty_floor_mask(plan.polygon_n2, intrinsics, down_T)[4, 4]
        if down.labels_hw[4, 4] == LABEL_FLOOR:
            halls += 1
            assert level.labels_hw[4, 4] == LABEL_WALL      # the hall's far wall
            assert 1.0 + HALL_DEPTH_RANGE_M[0] < level.depth_hw[4, 4] < 1.0 + HALL_DEPTH_RANGE_M[1] + 0.3
        else:
            assert down.labels_hw[4, 4] == level.labels_hw[4, 4] == LABEL_OTHER     # the outdoors
    assert 9 <= halls <= 19


@pytest.mark.parametrize('kind', ['L', 'T', 'U'])
def test_halls_stay_outside_the_room_and_leave_the_rest_of_the_scene_as_it_was(kind):
    n_halls = 0
    for seed in range(12):
        plan = sample_floorplan(np.random.default_rng([seed, 1]), kind)
        room = Polygon(plan.polygon_n2)
        scene = build_scene(plan, np.random.default_rng(seed), clutter=True)
        floors_t33 = scene.surfaces.vertices_t33[scene.surfaces.labels_t == LABEL_FLOOR]
        for triangle_33 in floors_t33:
            part = Polygon(triangle_33[:, :2])
            if not room.buffer(1e-6).contains(part):
                n_halls += 1
                assert part.intersection(room).area < 1e-6     # a hall's floor never lies in the room
        # without halls, the scene's other draws are the same
        bare = build_scene(plan, np.random.default_rng(seed), clutter=True, halls=False)
        a_t33, b_t33 = scene.surfaces.vertices_t33, bare.surfaces.vertices_t33
        k = next((i for i in range(len(b_t33)) if not np.array_equal(a_t33[i], b_t33[i])), len(b_t33))
        extra = len(a_t33) - len(b_t33)      # the hall's triangles, inserted in one place
        assert extra >= 0 and np.array_equal(a_t33[k + extra:], b_t33[k:])
    assert n_halls > 0


def _in_room(depth_hw, intrinsics, world_T_cam, plan):
    """(H, W) bool: the pixel's surface point lies inside the room's outline (not in a hall beyond a door)."""
    from perimeter_nodes.core.geometry import pixels_to_camera
    v_hw, u_hw = np.mgrid[:intrinsics.height, :intrinsics.width]
    cam_n3 = pixels_to_camera(u_hw.ravel(), v_hw.ravel(), depth_hw.ravel(), intrinsics)
    xy_n2 = cam_n3 @ world_T_cam[:2, :3].T + world_T_cam[:2, 3]
    return shapely.contains_xy(Polygon(plan.polygon_n2).buffer(1e-3), xy_n2[:, 0], xy_n2[:, 1]).reshape(depth_hw.shape)


@pytest.mark.parametrize('kind', ['rectangle', 'L', 'U'])
def test_the_empty_floor_mask_is_the_rendered_floor_of_the_room_without_furniture(kind):
    """The layout label: where an empty room shows floor, the mask says floor (pixel for pixel but
    for doorways, whose floor it leaves to the room beyond); furniture is looked through."""
    from perimeter_nodes.core.segmentation.data import CameraSampling, synthetic_frames
    from perimeter_nodes.core.synthetic.render import empty_floor_mask
    empty = CameraSampling(clutter_fraction=0.0)
    rng = np.random.default_rng(3)
    plan = sample_floorplan(rng, kind)
    scene = build_scene(plan, rng, clutter=False)
    intrinsics = Intrinsics(100.0, 100.0, 79.5, 59.5, 160, 120)
    for frame in synthetic_frames(11, 2, 3, 80, 64, empty):
        assert frame.layout_hw.dtype == np.uint8 and set(np.unique(frame.layout_hw)) <= {0, 1}
    cluttered = list(synthetic_frames(12, 2, 4, 80, 64, CameraSampling(clutter_fraction=1.0)))
    floor_shown = sum(int((f.labels_hw == LABEL_FLOOR).sum()) for f in cluttered)
    floor_in_layout = sum(int(((f.labels_hw == LABEL_FLOOR) & (f.layout_hw == 1)).sum()) for f in cluttered)
    hidden = sum(int(((f.labels_hw == LABEL_OTHER) & (f.layout_hw == 1)).sum()) for f in cluttered)
    assert floor_in_layout >= 0.99 * floor_shown and hidden > 0      # furniture stands on the layout's floor
    from perimeter_nodes.core.segmentation.data import look_pose
    centre = np.asarray(plan.polygon_n2).mean(axis=0)
    agree = []
    for yaw in np.linspace(0, 2 * np.pi, 6, endpoint=False):
        world_T_cam = look_pose(np.array([*centre, 1.4]), yaw, np.radians(-30), 0.0)
        if not Polygon(plan.polygon_n2).contains(Point(*centre)):
            continue
        view = render(scene, intrinsics, world_T_cam)
        mask_hw = empty_floor_mask(plan.polygon_n2, intrinsics, world_T_cam)
        agree.append(((view.labels_hw == LABEL_FLOOR) & _in_room(view.depth_hw, intrinsics, world_T_cam, plan)
                      == mask_hw).mean())
    assert agree and min(agree) > 0.99      # the rest: skirting boards' depth
    with pytest.raises(InputError, match='outline'):
        empty_floor_mask(np.zeros((2, 2)), intrinsics, np.eye(4))


def test_the_floor_layout_is_not_known_beyond_an_edge_no_wall_was_seen_on():
    """A real room's outline may close a gap the camera never saw a wall in (an open edge): floor
    beyond it may go on, so those pixels are not known; nor is any pixel of a camera outside."""
    from perimeter_nodes.core.segmentation.data import look_pose
    from perimeter_nodes.core.synthetic.render import empty_floor_layout, empty_floor_mask
    square_n2 = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0]])
    intrinsics = Intrinsics(60.0, 60.0, 39.5, 29.5, 80, 60)
    towards_x = look_pose(np.array([2.0, 2.0, 1.4]), 0.0, np.radians(-15), 0.0)     # edge 1 is x = 4
    floor_hw, known_hw = empty_floor_layout(square_n2, intrinsics, towards_x, 0.0)
    assert known_hw.all() and np.array_equal(floor_hw, empty_floor_mask(square_n2, intrinsics, towards_x))
    assert 0.1 < floor_hw.mean() < 0.9
    open_n = np.array([False, True, False, False])
    floor_open_hw, known_open_hw = empty_floor_layout(square_n2, intrinsics, towards_x, 0.0, open_n)
    assert np.array_equal(floor_open_hw, floor_hw)
    # rays that meet the floor beyond x = 4, having crossed it between its corners: unknown
    rows_hw, cols_hw = np.mgrid[0:60, 0:80]
    rays_3n = towards_x[:3, :3] @ np.stack([(cols_hw.ravel() - 39.5) / 60.0, (rows_hw.ravel() - 29.5) / 60.0,
                                            np.ones(80 * 60)])
    reach_n = np.where(rays_3n[2] < 0, -1.4 / np.minimum(rays_3n[2], -1e-9), 0.0)
    crossing_y_n = 2.0 + rays_3n[1] * (2.0 / np.maximum(rays_3n[0], 1e-9))
    beyond_hw = ((2.0 + reach_n * rays_3n[0] > 4.0) & (crossing_y_n > 0) & (crossing_y_n < 4)).reshape(60, 80)
    assert beyond_hw.any() and not known_open_hw[beyond_hw].any() and known_open_hw[~beyond_hw].all()
    outside = look_pose(np.array([6.0, 2.0, 1.4]), np.pi, np.radians(-15), 0.0)
    assert not empty_floor_layout(square_n2, intrinsics, outside, 0.0)[1].any()
    with pytest.raises(InputError, match='one flag per outline edge'):
        empty_floor_layout(square_n2, intrinsics, towards_x, 0.0, np.zeros(3, bool))
