"""wall_seg: labels each depth frame 0 other, 1 floor, 2 wall, 3 ceiling on /perimeter/labels
(mono8, the depth's header). `segmenter: geometric` labels from depth normals and the gravity the
pose gives; `segmenter: gated` runs the PSPNet of models/ on the colour image and gates its wall
probability with that geometry; `segmenter: auto` (default) is geometric while the camera
publishes depth (`camera_depth_topic` has a publisher) and the network alone while it does not:
an RGB-only camera gets the network's labels of every colour image with a pose, without waiting
for depth (multi-view stereo gives depth for keyframes only, and none while the camera only
turns), which the floor-contact walls of tsdf_fuser need. The network is loaded on the lifecycle's configure transition and released on
cleanup; a model that cannot be loaded leaves the node on the geometric path, said in its
diagnostics. `segmenter` is read at start (it decides whether the colour image is subscribed);
`model_name` and `torch_threads` at each configure."""
from __future__ import annotations

import numpy as np
from sensor_msgs.msg import Image

from ..core.io import messages
from ..core.segmentation.geometric import GeometricSegConfig
from ..core.segmentation.labeller import LABELLER_INPUTS, Labeller, LabellerConfig
from ..core.sync import StampMatcher
from .base import GraphNode, run
from .inputs import CameraInputs, sensor_depth_published
from .qos import stream_qos


class WallSegNode(GraphNode):
    def __init__(self, **kwargs):
        super().__init__('wall_seg', **kwargs)
        self.geometric_config = self.declare_config(GeometricSegConfig)
        self.mode = self.declare_config(LabellerConfig).segmenter   # model_name: read on configure
        self.labeller: Labeller | None = None      # made by configure_resources
        self.camera_depth_topic = self.param('camera_depth_topic', '/camera/depth/image_raw',
                                             "auto: the camera's own depth topic (no publisher: RGB-only)")
        self.param('torch_threads', 1, 'CPU threads of the network (read on configure)', (1, 64),
                   on_configure=True)
        self.tolerance_ns = int(1e6 * self.param('stamp_tolerance_ms', 20.0, 'largest stamp difference matched (ms)',
                                                 (0.0, 1000.0)))
        self.matchers = None  # made on configure
        self.output_topic = self.param('output_topic', '/perimeter/labels', 'labels output')
        self.inputs = CameraInputs(self, on_pose=self._on_pose, on_depth=self._on_depth,
                                   on_image=self._on_image if self.mode not in ('geometric', 'all_wall') else None,
                                   depth_topic_param='input_depth_topic', depth_topic_default='/perimeter/depth',
                                   depth_is_sensor=False, image_wanted=self._wants_image)

    def configure_resources(self) -> None:
        """Makes the labeller, loading the network unless `segmenter: geometric` (a model that cannot
        be loaded leaves the node on the geometric labeller, said in its diagnostics), the publisher
        and the subscriptions."""
        self.pub = self.create_publisher(Image, self.output_topic, stream_qos())
        import torch
        torch.set_num_threads(int(self.get_parameter('torch_threads').value))
        config = self.read_config(LabellerConfig, LabellerConfig(geometric=self.geometric_config))
        model_name = config.model_name
        self.labeller = Labeller(config, strict=False)
        self.status_message = 'ok'
        if self.labeller.fallback_reason is not None:
            self.status_message = f'segmentation model unavailable, using the geometric labeller: ' \
                                  f'{self.labeller.fallback_reason}'
            self.get_logger().error(self.status_message)
        self.diagnostic_values['model'] = model_name if self.labeller.network is not None else \
            'geometric (fallback)' if self.labeller.fallback_reason else self.mode
        # frames wait for the inputs of the labeller in use (its own matcher)
        self.matchers = {labeller: StampMatcher(keys, self.tolerance_ns, max_buffer=60)
                         for labeller, keys in LABELLER_INPUTS.items()}
        self._labeller = self._labeller_in_use()
        self.diagnostic_values['labeller'] = self._labeller
        self.inputs.subscribe()

    def release_resources(self) -> None:
        self.labeller = self.matchers = None
        self.diagnostic_values['model'] = 'none (unconfigured)'

    def _labeller_in_use(self) -> str:
        return self.labeller.labeller_for(camera_depth=sensor_depth_published(self, self.camera_depth_topic))

    def _matcher(self) -> StampMatcher:
        """The matcher of the labeller in use; frames pending in the other one are dropped on a switch."""
        labeller = self._labeller_in_use()
        if labeller != self._labeller:
            old = self.matchers[self._labeller]
            self._labeller = labeller
            self.diagnostic_values['labeller'] = labeller
            if old.pending():
                self._handle([], old.drain('the labeller changed (camera depth appeared or went away)'))
        return self.matchers[labeller]

    def _wants_image(self) -> bool:
        """Before an image is decoded: whether the labeller in use needs it (the geometric one does not)."""
        return 'image' in self._matcher().streams

    def _on_image(self, stamp_ns: int, rgb_hw3: np.ndarray) -> None:
        # only called after _wants_image said yes for this image
        self._handle(*self._matcher().add('image', stamp_ns, rgb_hw3))

    def _on_pose(self, stamp_ns: int, world_T_cam: np.ndarray) -> None:
        self._handle(*self._matcher().add('pose', stamp_ns, world_T_cam))

    def _on_depth(self, stamp_ns: int, depth_hw: np.ndarray) -> None:
        matcher = self._matcher()
        if 'depth' in matcher.streams:     # the network alone labels without depth
            self._handle(*matcher.add('depth', stamp_ns, depth_hw))

    def _handle(self, matched: list, dropped: list) -> None:
        self.handle_frames(matched, dropped, self._label)

    def _label(self, m) -> None:
        depth_hw = m.items.get('depth')
        with self.timed('segmentation'):
            K_33 = None if depth_hw is None else self.inputs.intrinsics_for(depth_hw.shape, 'depth', resampled=True).K_33
            labels, layout_floor = self.labeller.label_with_layout(self._labeller, m.items.get('image'), depth_hw, K_33,
                                                                   m.items.get('pose'))
            raw = messages.serialize(messages.labels_to_image(labels, m.stamp_ns, self.inputs.camera_frame,
                                                              layout_floor))
        self.pub.publish(raw)
        self.counters['frames_out'] += 1


def main(args=None) -> int:
    return run(WallSegNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
