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
is finished (depth published, or none: not a keyframe, no neighbour yet, MVS failed, or no use for
it: while tsdf_fuser says on `stereo_wanted_topic` that its fusion has none, e.g. the floor height
given and the floor scan walls, keyframes get no stereo, which costs a few hundred ms each). Sensor depth
frames are reported downstream, or `dropped` here.
"""
from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
from sensor_msgs.msg import Image
from std_msgs.msg import Bool, Header

from ..core.depth import NetworkDepthConfig
from ..core.depth.classical import ClassicalConfig
from ..core.depth.consistency import ConsistencyConfig
from ..core.depth.keyframes import NeighbourConfig
from ..core.depth.sensor import DEFAULT_FUSION_WIDTH_PX, at_fusion_resolution, same_aspect
from ..core.depth.stereo import StereoConfig, StereoDepth, StereoStatus
from ..core.errors import ModelError
from ..core.io import messages
from ..core.sync import FrameGate, StampMatcher
from ..core.types import PosedFrame
from .base import (FRAME_DONE_HISTORY, FRAME_DONE_TOPIC, STEREO_WANTED_TOPIC, FrameRejected, FrameStatus, GraphNode,
                   frame_end, run)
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
        self.fusion_width_px = self.param('fusion_width_px', DEFAULT_FUSION_WIDTH_PX,
                                          "width of the published depth (px; the colour image's aspect, at most its "
                                          'width): the resolution segmentation and fusion work at', (16, 8192))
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
        self.stereo_wanted_topic = self.param('stereo_wanted_topic', STEREO_WANTED_TOPIC,
                                              "tsdf_fuser's word on whether stereo depth is of use now: while it "
                                              'says false, keyframes get no stereo (none said: they do)')
        self.neighbour_config = self.declare_config(NeighbourConfig)
        self.mvs_config = self.declare_config(ClassicalConfig)
        self.network_config = self.declare_config(NetworkDepthConfig)
        self.consistency_config = self.declare_config(ConsistencyConfig)
        self.declare_config(StereoConfig)       # method and model (read on configure), keyframe selection
        self.param('torch_threads', 1, 'CPU threads of the cost volume and network (read on configure)', (1, 64),
                   on_configure=True)
        self.stereo: StereoDepth | None = None      # made by configure_resources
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
        self._stereo_wanted = True
        self.subscribe(Bool, self.stereo_wanted_topic, self._on_stereo_wanted, latched_qos())
        self.inputs.subscribe()
        import torch
        torch.set_num_threads(int(self.get_parameter('torch_threads').value))
        config = self.read_config(StereoConfig, StereoConfig(classical=self.mvs_config, network=self.network_config,
                                                             neighbours=self.neighbour_config,
                                                             consistency=self.consistency_config))
        method, model_name = config.method, config.model_name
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

    def _on_stereo_wanted(self, raw: bytes) -> None:
        wanted = bool(messages.deserialize(raw, messages.BOOL).data)
        if wanted != self._stereo_wanted:
            self.get_logger().info('stereo depth is of use again: estimating keyframes' if wanted else
                                   'the fusion has no use for stereo depth now (floor given, floor scan walls): '
                                   'keyframes get none')
        self._stereo_wanted = wanted
        self.diagnostic_values['stereo_wanted'] = str(wanted).lower()

    def _mvs_frame(self, m) -> None:
        if not self._stereo_wanted:
            self.counters['stereo_not_needed'] += 1
            self.frame_done(m.stamp_ns, FrameStatus.DEPTH_DONE)
            return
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
