"""mvs_depth: publishes /perimeter/depth (32FC1 metres, the colour image's header) per frame, at
the resolution fusion uses (`fusion_width_px`, the colour image's aspect; never above the colour
resolution; downstream intrinsics are camera_info scaled to it).

Sensor depth, when the camera has it, passes through (16UC1 millimetres become metres, invalid
values 0). This node is the head of the RGB-D graph: it admits a frame only while fewer than
`max_frames_in_flight` of the frames it admitted are still being labelled and fused (their end on
/perimeter/frame_done); a frame arriving while the graph is busy waits as the one candidate, a
newer one replaces it, and the frames in between are skipped whole (`skipped_busy`). So under load
the graph fuses at the rate of its slowest stage, with the newest frames, instead of each node
dropping different ones (core.sync.FrameGate). For RGB-only input, depth comes from multi-view stereo
on keyframes: a 64-plane cost volume over stored past frames within 0.3 m / 25 deg (40 deg when
none is within 25) whose baseline gives enough parallax at the scene depth (the median of the
previous estimate; 2.5 m when none passes at that), turned into depth by the classical winner-take-all path
(`mvs_method: classical`, the default: it measures better on the real captures) or by the trained
MVDepthNet-style network (`network`, models/<model_name>.pt; a model that cannot be loaded falls
back to classical, said in diagnostics). Pixels without a confident depth are 0, never guessed, and
so are those that none of the last few keyframes' depth maps confirms (`ConsistencyFilter`; the
first keyframe's depth is all 0). The classical thresholds follow each keyframe's image noise
(`low_noise_sigma`; the choice is `classical_thresholds` in diagnostics). Stereo depth is an extra
for an RGB-only frame, not its end: every such frame is labelled and fused (as a floor scan) by
the nodes downstream, which report its end; here each gets frame_done `depth_done` once its stereo
is finished (depth published, or none: not a keyframe, no neighbour yet, MVS failed). Sensor depth
frames are reported downstream, or `dropped` here.
"""
from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
from sensor_msgs.msg import Image
from std_msgs.msg import Header

from ..core.depth import DEFAULT_DEPTH_MODEL, NetworkDepthConfig
from ..core.depth.classical import ClassicalConfig
from ..core.depth.consistency import ConsistencyConfig
from ..core.depth.keyframes import NeighbourConfig
from ..core.depth.sensor import DEFAULT_FUSION_WIDTH_PX, at_fusion_resolution, same_aspect
from ..core.depth.stereo import StereoConfig, StereoDepth, StereoStatus
from ..core.errors import ModelError
from ..core.io import messages
from ..core.sync import FrameGate, StampMatcher
from ..core.types import PosedFrame
from .base import FRAME_DONE_HISTORY, FRAME_DONE_TOPIC, FrameRejected, FrameStatus, GraphNode, frame_end, run
from .inputs import CameraInputs, sensor_depth_published
from .qos import latched_qos, stream_qos


class MvsDepthNode(GraphNode):
    def __init__(self, **kwargs):
        super().__init__('mvs_depth', **kwargs)
        self.mode = self.param('depth_source', 'auto', 'auto: sensor depth when the depth topic publishes, '
                               'else multi-view stereo; sensor; mvs', choices=('auto', 'sensor', 'mvs'))
        self.tolerance_ns = int(1e6 * self.param('stamp_tolerance_ms', 20.0, 'largest stamp difference matched (ms)',
                                                 (0.0, 1000.0)))
        self.output_topic = self.param('output_topic', '/perimeter/depth', 'depth output')
        self.fusion_width_px = self.param('fusion_width_px', DEFAULT_FUSION_WIDTH_PX, 'width of the published depth (px; the colour '
                                          "image's aspect, at most its width): the resolution segmentation and "
                                          'fusion work at', (16, 8192))
        self.gate_limits = (
            self.param('max_frames_in_flight', 3, 'sensor depth: frames admitted while earlier ones are still '
                       'being labelled and fused (0: every frame, no flow control)', (0, 100)),
            self.param('frame_in_flight_timeout_s', 2.0, 'an admitted frame whose end is not reported within this '
                       'frees its slot (s)', (0.05, 600.0)))
        self.depth_grace_ns = int(1e9 * self.param(
            'depth_grace_s', 1.0, 'auto mode: stream time to wait for a first depth image before using MVS, '
            'while the depth topic has a publisher (s)',
            (0.0, 30.0)))
        self.depth_timeout_ns = int(1e9 * self.param(
            'depth_timeout_s', 2.0, 'auto mode: stream time without a sensor depth image after which the node '
            'falls back to multi-view stereo (until depth comes back) (s)', (0.1, 600.0)))
        n = NeighbourConfig()
        self.neighbour_config = NeighbourConfig(
            max_translation_m=self.param('max_translation_m', n.max_translation_m,
                                         'largest neighbour distance to the reference (m)', (0.01, 5.0)),
            max_rotation_deg=self.param('max_rotation_deg', n.max_rotation_deg,
                                        'largest neighbour rotation to the reference (deg)', (0.1, 180.0)),
            fallback_rotation_deg=self.param('fallback_rotation_deg', n.fallback_rotation_deg,
                                             'largest neighbour rotation when none is within max_rotation_deg '
                                             '(deg; 0: none)', (0.0, 180.0)),
            fallback_scene_depth_m=self.param('fallback_scene_depth_m', n.fallback_scene_depth_m,
                                              'parallax test at this depth when none passes at the last '
                                              "estimate's median depth (m)", (0.1, 100.0)),
            min_baseline_m=self.param('min_baseline_m', n.min_baseline_m,
                                      'smallest neighbour baseline (m), against pose noise', (0.0, 1.0)),
            min_parallax=self.param('min_parallax', n.min_parallax,
                                    'smallest neighbour baseline / scene depth (rad of parallax)', (0.0, 0.5)),
            max_neighbours=self.param('max_neighbours', n.max_neighbours, 'neighbours per cost volume', (1, 16)),
            store_min_translation_m=self.param('store_min_translation_m', n.store_min_translation_m,
                                               'a frame is stored as a neighbour candidate after this much '
                                               'motion (m)', (0.0, 1.0)),
            store_min_rotation_deg=self.param('store_min_rotation_deg', n.store_min_rotation_deg,
                                              'or after this much rotation (deg)', (0.0, 90.0)),
            buffer_size=self.param('buffer_size', n.buffer_size, 'frames kept for neighbour search', (2, 500)))
        c = ClassicalConfig()
        self.mvs_config = ClassicalConfig(
            working_width=self.param('mvs_working_width', c.working_width,
                                     'classical: MVS image width (px; the network runs at its trained width)',
                                     (32, 2048)),
            z_min_m=self.param('z_min_m', c.z_min_m, 'classical: nearest depth hypothesis (m)', (0.05, 10.0)),
            z_max_m=self.param('z_max_m', c.z_max_m, 'classical: farthest depth hypothesis (m)', (0.5, 100.0)),
            n_planes=self.param('n_planes', c.n_planes, 'classical: depth hypotheses of the cost volume', (8, 256)),
            min_confidence=self.param('min_confidence', c.min_confidence,
                                      'classical: pixels below this confidence are left empty', (0.0, 0.99)),
            aggregation_radius_px=self.param('aggregation_radius_px', c.aggregation_radius_px,
                                             'classical: half size of the cost-aggregation window (px)', (0, 64)),
            aggregation_eps=self.param('aggregation_eps', c.aggregation_eps,
                                       'classical: guided-filter regulariser (grey variance; larger = box filter)',
                                       (1e-4, 10.0)),
            texture_std_full=self.param('texture_std_full', c.texture_std_full,
                                        'classical: local grey std (0-1) at which texture stops lowering the '
                                        'confidence', (1e-3, 1.0)),
            low_noise_sigma=self.param('low_noise_sigma', c.low_noise_sigma,
                                       'classical: image noise (grey std 0-1) below which the low_noise_* values '
                                       'apply to that image (0: never)', (0.0, 1.0)),
            low_noise_min_confidence=self.param('low_noise_min_confidence', c.low_noise_min_confidence,
                                                'classical, low-noise image: min_confidence', (0.0, 0.99)),
            low_noise_aggregation_radius_px=self.param('low_noise_aggregation_radius_px',
                                                       c.low_noise_aggregation_radius_px,
                                                       'classical, low-noise image: aggregation_radius_px', (0, 64)),
            low_noise_aggregation_eps=self.param('low_noise_aggregation_eps', c.low_noise_aggregation_eps,
                                                 'classical, low-noise image: aggregation_eps', (1e-4, 10.0)),
            low_noise_texture_std_full=self.param('low_noise_texture_std_full', c.low_noise_texture_std_full,
                                                  'classical, low-noise image: texture_std_full', (1e-3, 1.0)))
        self.stereo: StereoDepth | None = None      # made by configure_resources
        self.param('mvs_method', 'classical', 'classical (no weights) or network (the MVDepthNet of models/; '
                   'read on configure)', choices=('classical', 'network'), on_configure=True)
        self.param('model_name', DEFAULT_DEPTH_MODEL, 'network: depth model in models/ (read on configure)',
                   on_configure=True)
        self.network_config = NetworkDepthConfig(max_log_error=self.param(
            'max_log_error', NetworkDepthConfig().max_log_error,
            'network: pixels whose predicted log-depth error exceeds this are left empty', (0.001, 1.0)))
        self.param('torch_threads', 1, 'CPU threads of the cost volume and network (read on configure)', (1, 64),
                   on_configure=True)
        k = ConsistencyConfig()
        self.consistency_config = ConsistencyConfig(
            history=self.param('consistency_history', k.history,
                               'previous MVS depth maps a new one is checked against', (1, 20)),
            max_relative_difference=self.param('consistency_max_relative_difference', k.max_relative_difference,
                                               'largest relative depth difference that confirms a pixel',
                                               (0.001, 0.5)),
            min_agreeing=self.param('consistency_min_agreeing', k.min_agreeing,
                                    'previous depth maps that must confirm a pixel', (1, 20)))
        s = StereoConfig()
        self.keyframe_translation_m = self.param('keyframe_min_translation_m', s.keyframe_min_translation_m,
                                                 'a new MVS keyframe after this much motion (m)', (0.0, 5.0))
        self.keyframe_rotation_deg = self.param('keyframe_min_rotation_deg', s.keyframe_min_rotation_deg,
                                                'or after this much rotation (deg)', (0.0, 180.0))
        self.inputs = CameraInputs(self, on_image=self._on_image, on_pose=self._on_pose,
                                   on_depth=None if self.mode == 'mvs' else self._on_depth)

    def configure_resources(self) -> None:
        """Makes the stereo stage with the depth network (`mvs_method: network`; a model that cannot
        be loaded leaves the node on the classical path, said in its diagnostics), the stamp matchers,
        the frame gate, the publisher and the subscriptions."""
        self.pub = self.create_publisher(Image, self.output_topic, stream_qos())
        self.rgbd = StampMatcher(('image', 'depth'), self.tolerance_ns)
        self.mvs = StampMatcher(('image', 'pose'), self.tolerance_ns)
        self.gate = FrameGate(*self.gate_limits, clock=time.monotonic)
        self._last_depth_ns: int | None = None      # stamp of the last sensor depth image
        self._stream_ns = 0                          # the latest image or pose stamp: stream time
        self._using_mvs: bool | None = None
        self._first_image_ns: int | None = None
        self.subscribe(Header, FRAME_DONE_TOPIC, self._on_frame_done, latched_qos(FRAME_DONE_HISTORY))
        self.inputs.subscribe()
        import torch
        torch.set_num_threads(int(self.get_parameter('torch_threads').value))
        method, model_name = self.get_parameter('mvs_method').value, self.get_parameter('model_name').value
        config = StereoConfig(method=method, model_name=model_name, classical=self.mvs_config,
                              network=self.network_config, neighbours=self.neighbour_config,
                              consistency=self.consistency_config,
                              keyframe_min_translation_m=self.keyframe_translation_m,
                              keyframe_min_rotation_deg=self.keyframe_rotation_deg)
        self.status_message = 'ok'
        try:
            self.stereo = StereoDepth(config)
            self.diagnostic_values['depth_method'] = method if method == 'classical' else f'network ({model_name})'
        except ModelError as err:
            self.status_message = f'depth model unavailable, using classical multi-view stereo: {err}'
            self.get_logger().error(self.status_message)
            self.stereo = StereoDepth(replace(config, method='classical'))
            self.diagnostic_values['depth_method'] = 'classical (fallback)'

    def release_resources(self) -> None:
        self.stereo = self.rgbd = self.mvs = self.gate = None
        self.diagnostic_values['depth_method'] = 'none (unconfigured)'

    def _on_depth(self, stamp_ns: int, depth_hw: np.ndarray) -> None:
        self._last_depth_ns = stamp_ns if self._last_depth_ns is None else max(self._last_depth_ns, stamp_ns)
        self._handle(*self.rgbd.add('depth', stamp_ns, depth_hw), passthrough=True)

    def _on_pose(self, stamp_ns: int, world_T_cam: np.ndarray) -> None:
        if self._uses_mvs(stamp_ns):
            self._handle(*self.mvs.add('pose', stamp_ns, world_T_cam), passthrough=False)

    def _on_image(self, stamp_ns: int, rgb_hw3: np.ndarray) -> None:
        if self._first_image_ns is None:
            self._first_image_ns = stamp_ns
        in_grace = (self.mode == 'auto' and stamp_ns - self._first_image_ns < self.depth_grace_ns
                    and sensor_depth_published(self, self.inputs.depth_topic))
        if self._uses_mvs(stamp_ns) and not in_grace:
            if self.rgbd.pending():
                self._handle([], self.rgbd.drain('no depth image arrived for it'), passthrough=True)
            self._handle(*self.mvs.add('image', stamp_ns, rgb_hw3), passthrough=False)
        else:
            self._handle(*self.rgbd.add('image', stamp_ns, rgb_hw3), passthrough=True)

    def _uses_mvs(self, stamp_ns: int) -> bool:
        """auto: MVS while no sensor depth image has come within depth_timeout_s of stream time
        (none yet, or the depth topic stopped); the switches are logged and shown in /diagnostics."""
        if self.mode != 'auto':
            return self.mode == 'mvs'
        self._stream_ns = max(self._stream_ns, stamp_ns)    # topics arrive out of step: never decide backwards
        silent_ns = None if self._last_depth_ns is None else self._stream_ns - self._last_depth_ns
        uses = silent_ns is None or silent_ns > self.depth_timeout_ns
        if uses != self._using_mvs:
            if uses and silent_ns is not None:
                self.warn('depth_fallback', f'no sensor depth image for {silent_ns * 1e-9:.1f} s of stream time: '
                                            'falling back to multi-view stereo')
            elif not uses and self._using_mvs:
                self.get_logger().info('sensor depth is back: passing it through')
            self._using_mvs = uses
            self.diagnostic_values['depth_source_in_use'] = 'mvs' if uses else 'sensor'
        return uses

    def _handle(self, matched: list, dropped: list, passthrough: bool) -> None:
        self.handle_frames(matched, dropped, self._offer_sensor_frame if passthrough else self._mvs_frame,
                           drop_status=FrameStatus.DROPPED if passthrough else FrameStatus.DEPTH_DONE)

    def _offer_sensor_frame(self, m) -> None:
        admitted, skipped = self.gate.offer(m.stamp_ns, m)
        self._pass_admitted(admitted)
        for stamp_ns in skipped:
            self.counters[FrameStatus.SKIPPED_BUSY.value] += 1
            self.frame_done(stamp_ns, FrameStatus.SKIPPED_BUSY)

    def _pass_admitted(self, admitted: list) -> None:
        self.handle_frames([m for _, m in admitted], [], self._publish_sensor_depth)
        self.counters['gate_expired'] = self.gate.expired

    def _on_frame_done(self, raw: bytes) -> None:
        stamp_ns = frame_end(raw)
        if stamp_ns is not None:
            self._pass_admitted(self.gate.ended(stamp_ns))

    def _mvs_frame(self, m) -> None:
        rgb_hw3 = m.items['image']
        intr = self.inputs.intrinsics_for(rgb_hw3.shape, 'image')
        with self.timed('depth'):
            result = self.stereo.process(PosedFrame(m.stamp_ns, rgb_hw3, intr, m.items['pose']))
        if result.status is StereoStatus.NOT_KEYFRAME:
            self.counters['not_keyframes'] += 1
            self.frame_done(m.stamp_ns, FrameStatus.DEPTH_DONE)
            return
        if result.status is not StereoStatus.DEPTH:
            raise FrameRejected(result.status.value, result.message)
        if result.estimate.image_noise_sigma is not None:
            kind = 'low-noise' if result.estimate.low_noise else 'noisy'
            self.diagnostic_values['classical_thresholds'] = \
                f'{kind} (image noise {result.estimate.image_noise_sigma:.4f})'
        self.counters['keyframes'] += 1
        self._publish(m.stamp_ns, result.depth_hw, rgb_hw3.shape)
        self.frame_done(m.stamp_ns, FrameStatus.DEPTH_DONE)

    def _publish_sensor_depth(self, m) -> None:
        rgb_hw3, depth_hw = m.items['image'], m.items['depth']
        h, w = rgb_hw3.shape[:2]
        if not same_aspect(depth_hw.shape, rgb_hw3.shape):
            self.warn('depth_resized', f'depth {depth_hw.shape[1]}x{depth_hw.shape[0]} has another aspect than the '
                                       f'colour image {w}x{h}: resized to it (register the depth to the colour '
                                       'camera)')
        self._publish(m.stamp_ns, depth_hw, rgb_hw3.shape)

    def _publish(self, stamp_ns: int, depth_hw: np.ndarray, colour_shape: tuple) -> None:
        """Publish depth resampled to the fusion resolution (nearest: no depths mixed across edges)."""
        with self.timed('depth'):
            depth_hw = at_fusion_resolution(depth_hw, colour_shape, self.fusion_width_px)
            raw = messages.serialize(messages.depth_to_image(depth_hw, stamp_ns, self.inputs.camera_frame))
        self.pub.publish(raw)
        self.counters['frames_out'] += 1


def main(args=None) -> int:
    return run(MvsDepthNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
