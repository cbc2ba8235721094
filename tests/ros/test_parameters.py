"""Parameters: declared from the core config dataclasses, and the params file and the reference
written from those declarations."""
import pytest
from rclpy.parameter import Parameter

pytestmark = pytest.mark.ros


def test_the_params_file_and_the_reference_are_the_declarations():
    from perimeter_nodes.launch.params import (GRAPH_CHOICES, default_params_path, node_parameters, params_markdown,
                                               params_yaml, reference_path)
    parameters = node_parameters()
    assert set(parameters) == {'mvs_depth', 'wall_seg', 'tsdf_fuser', 'perimeter_estimator'}
    for node, choices in GRAPH_CHOICES.items():
        declared = {name for name, *_ in parameters[node]}
        assert set(choices) <= declared, f'GRAPH_CHOICES names parameters {node} does not declare'
    stale = 'is not what the nodes declare: run `perimeter params --write`'
    assert default_params_path().read_text() == params_yaml(parameters), f'config/perimeter.yaml {stale}'
    assert reference_path().read_text() == params_markdown(parameters), f'docs/parameters.md {stale}'


def test_each_setting_is_a_parameter_with_the_dataclass_default(context):
    import dataclasses
    import math

    from perimeter_nodes.core.config import settings
    from perimeter_nodes.core.depth.stereo import StereoConfig
    from perimeter_nodes.core.fusion.wall_fusion import FusionConfig
    from perimeter_nodes.core.perimeter.estimator import PerimeterConfig
    from perimeter_nodes.core.perimeter.tracking import HoldConfig
    from perimeter_nodes.core.segmentation.labeller import LabellerConfig
    from perimeter_nodes.ros.mvs_depth import MvsDepthNode
    from perimeter_nodes.ros.perimeter_estimator import PerimeterEstimatorNode
    from perimeter_nodes.ros.tsdf_fuser import TsdfFuserNode
    from perimeter_nodes.ros.wall_seg import WallSegNode

    def nested(config_cls):     # a config and the configs it holds
        out = [config_cls]
        for f in dataclasses.fields(config_cls):
            if f.default_factory is not dataclasses.MISSING and dataclasses.is_dataclass(f.default_factory):
                out += nested(f.default_factory)
        return out

    for node_cls, config_cls in ((MvsDepthNode, StereoConfig), (WallSegNode, LabellerConfig),
                                 (TsdfFuserNode, FusionConfig), (PerimeterEstimatorNode, PerimeterConfig),
                                 (PerimeterEstimatorNode, HoldConfig)):
        node = node_cls(context=context, parameter_overrides=[Parameter('autostart', value=False)])
        try:
            for cls in nested(config_cls):
                defaults = cls()
                for f, s in settings(cls):
                    name = s.name or f.name
                    value, default = node.get_parameter(name).value, getattr(defaults, f.name)
                    assert value == default or (math.isnan(value) and math.isnan(default)), (node_cls, name)
                    assert node.describe_parameter(name).read_only is not s.runtime, (node_cls, name)
        finally:
            node.destroy_node()


def test_a_parameter_a_config_refuses_is_a_clear_error_and_a_runtime_one_is_read_on_configure(context):
    from rclpy.parameter import Parameter as P

    from perimeter_nodes.ros.wall_seg import WallSegNode
    with pytest.raises(ValueError, match=r'parameters rejected \(ConsistencyConfig\).*min_agreeing'):
        from perimeter_nodes.ros.mvs_depth import MvsDepthNode
        MvsDepthNode(context=context, parameter_overrides=[P('consistency_min_agreeing', value=5),
                                                           P('autostart', value=False)])
    node = WallSegNode(context=context, parameter_overrides=[P('segmenter', value='geometric')])
    try:
        assert not node.set_parameters([P('wall_min_height_m', value=0.3)])[0].successful   # read-only
        assert node.set_parameters([P('model_name', value='other')])[0].successful
        for trigger in (node.trigger_deactivate, node.trigger_cleanup, node.trigger_configure):
            assert trigger().to_label() == 'transition_success'
        assert node.labeller.config.model_name == 'other' and node.labeller.config.segmenter == 'geometric'
    finally:
        node.destroy_node()
