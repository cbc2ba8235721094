"""Wall segmentation network: architecture shapes, weights loader, augmentation, inference, seg-eval CLI."""
import argparse
import dataclasses
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from tqdm import tqdm

from perimeter_nodes.commands import seg_eval
from perimeter_nodes.core.errors import ConfigError, InputError, ModelError
from perimeter_nodes.core.io import messages
from perimeter_nodes.core.io.bag import BagWriter
from perimeter_nodes.core.segmentation import data as seg_data
from perimeter_nodes.core.segmentation.data import IGNORE_LABEL, AugmentConfig, LabelledFrame, augment, synthetic_frames
from perimeter_nodes.core.segmentation.evaluation import WallScorer
from perimeter_nodes.core.segmentation.network import NetworkSegmenter
from perimeter_nodes.core.segmentation.pspnet import (PRESETS, PSPNet, PSPNetConfig, PyramidPooling, inference_copy,
                                                      normalize_rgb)
from perimeter_nodes.core.segmentation.weights import load_segmentation_model, save_segmentation_model
from perimeter_nodes.core.types import Intrinsics, PosedFrame

TINY = PSPNetConfig(backbone='resnet18', base_width=8, output_stride=16, head_channels=8)


@pytest.fixture(scope='module')
def tiny_models_dir(tmp_path_factory):
    torch.manual_seed(0)
    folder = tmp_path_factory.mktemp('models')
    save_segmentation_model(PSPNet(TINY).eval(), 'tiny', folder, command='test', seed=0, metrics={}, training={})
    return folder


@pytest.fixture(scope='module')
def frames():
    """Three rendered 80x64 views of one synthetic room."""
    return list(synthetic_frames(seed=7, n_rooms=1, frames_per_room=3, width=80, height=64))


@pytest.mark.parametrize('name', ['pspnet_r18', 'pspnet_r50', 'pspnet_r18_decoder', 'pspnet_r50_decoder'])
def test_pspnet_shapes_both_backbones(name):
    config = PRESETS.get(name) or dataclasses.replace(PRESETS['pspnet_r50'], base_width=16, decoder_channels=16)
    model = PSPNet(config).eval()
    rgb_b3hw = torch.randn(1, 3, 48, 64)
    with torch.inference_mode():
        low_bchw, features_bchw = model.backbone(rgb_b3hw)
        logits_b4hw = model(rgb_b3hw)
    stride = config.output_stride
    assert features_bchw.shape == (1, model.backbone.out_channels, 48 // stride, 64 // stride)
    assert low_bchw.shape[-2:] == (48 // 4, 64 // 4)
    assert (model.decoder is not None) == (config.decoder_channels > 0)
    expansion = 1 if name.startswith('pspnet_r18') else 4
    assert model.backbone.out_channels == 8 * config.base_width * expansion
    assert logits_b4hw.shape == (1, 4 + config.layout_head, 48, 64)


@pytest.mark.parametrize('name', ['pspnet_r18', 'pspnet_r50_decoder'])
def test_the_inference_copy_gives_the_models_outputs_without_batch_norms_and_leaves_the_model(name):
    torch.manual_seed(0)
    config = PRESETS.get(name) or dataclasses.replace(PRESETS['pspnet_r50'], base_width=16, decoder_channels=16)
    model = PSPNet(config)
    for module in model.modules():    # batch norms with statistics of their own, not the identity's
        if isinstance(module, torch.nn.BatchNorm2d):
            module.running_mean.uniform_(-0.5, 0.5)
            module.running_var.uniform_(0.5, 2.0)
            module.weight.data.uniform_(0.5, 1.5)
    before = {key: value.clone() for key, value in model.state_dict().items()}
    copy = inference_copy(model)
    assert not any(isinstance(module, torch.nn.BatchNorm2d) for module in copy.modules())
    assert model.training and any(isinstance(module, torch.nn.BatchNorm2d) for module in model.modules())
    assert all(torch.equal(before[key], value) for key, value in model.state_dict().items())
    rgb_b3hw = torch.randn(1, 3, 64, 96)
    with torch.inference_mode():
        expected = model.eval()(rgb_b3hw)
        got = copy(rgb_b3hw)
    assert got.shape == expected.shape
    assert torch.allclose(got, expected, atol=1e-4 * float(expected.abs().max()))


def test_pyramid_pooling_bins_and_channels():
    pyramid = PyramidPooling(64, (1, 2, 3, 6))
    assert [branch[0].output_size for branch in pyramid.branches] == [1, 2, 3, 6]
    assert pyramid.out_channels == 128
    out_bchw = pyramid.eval()(torch.randn(2, 64, 12, 10))
    assert out_bchw.shape == (2, 128, 12, 10)


def test_normalize_rgb_layout():
    rgb_bhw3 = torch.zeros(2, 5, 7, 3, dtype=torch.uint8)
    rgb_bhw3[..., 0] = 255
    out_b3hw = normalize_rgb(rgb_bhw3)
    assert out_b3hw.shape == (2, 3, 5, 7)
    assert out_b3hw[:, 0].min() > 2.0 and out_b3hw[:, 1].max() < -1.5


def test_loader_roundtrip_and_rejects_bad_files(tiny_models_dir, tmp_path):
    model = load_segmentation_model('tiny', tiny_models_dir)
    assert not model.training and model.config == TINY
    with pytest.raises(ModelError, match='train-seg'):
        load_segmentation_model('absent', tiny_models_dir)
    bad = tmp_path / 'bad'
    bad.mkdir()
    for suffix in ('.pt', '.manifest.json'):
        (bad / f'tiny{suffix}').write_bytes((tiny_models_dir / f'tiny{suffix}').read_bytes())
    weights = bytearray((bad / 'tiny.pt').read_bytes())
    weights[len(weights) // 2] ^= 0xFF
    (bad / 'tiny.pt').write_bytes(bytes(weights))
    with pytest.raises(ModelError, match='corrupt'):
        load_segmentation_model('tiny', bad)
    (bad / 'tiny.pt').write_bytes((tiny_models_dir / 'tiny.pt').read_bytes())
    manifest = json.loads((bad / 'tiny.manifest.json').read_text())
    manifest['architecture']['base_width'] = 16
    (bad / 'tiny.manifest.json').write_text(json.dumps(manifest))
    with pytest.raises(ModelError, match='do not belong together'):
        load_segmentation_model('tiny', bad)
    (bad / 'tiny.manifest.json').write_text('{not json')
    with pytest.raises(ModelError, match='unreadable'):
        load_segmentation_model('tiny', bad)


def _label_coded_frame():
    """64x80 frame of 8x8 label blocks whose RGB encodes the label (label * 60 in every channel)."""
    rng = np.random.default_rng(3)
    labels_hw = np.kron(rng.integers(0, 4, (8, 10)), np.ones((8, 8), np.int64)).astype(np.uint8)
    return np.repeat((labels_hw * 60)[..., None], 3, axis=2).astype(np.uint8), labels_hw


def test_augmentation_keeps_labels_aligned():
    rgb_hw3, labels_hw = _label_coded_frame()
    config = AugmentConfig(crop_hw=(48, 56), p_photometric=0.0)
    kernel = np.ones((3, 3), np.uint8)
    for seed in range(10):
        out_rgb_hw3, out_labels_hw = augment(rgb_hw3, labels_hw, np.random.default_rng(seed), config)
        assert out_rgb_hw3.shape == (48, 56, 3) and out_labels_hw.shape == (48, 56)
        labelled = out_labels_hw != IGNORE_LABEL
        # Away from block borders (where the linear RGB resize blends), RGB still encodes the label.
        interior = labelled & (cv2.erode(out_labels_hw, kernel) == cv2.dilate(out_labels_hw, kernel))
        interior[[0, -1]] = interior[:, [0, -1]] = False    # their neighbours outside the crop are unknown
        assert interior.sum() > 300
        assert (np.abs(out_rgb_hw3[..., 0].astype(int) - 60 * out_labels_hw.astype(int))[interior] <= 2).all()
        assert (out_rgb_hw3[~labelled] == 0).all()    # padding is black and unlabelled
        # a stack of label maps (the classes and the layout) moves as one
        _, out_maps_hw2 = augment(rgb_hw3, np.stack([labels_hw, 3 - labels_hw], axis=-1),
                                  np.random.default_rng(seed), config)
        assert np.array_equal(out_maps_hw2[..., 0], out_labels_hw)
        assert np.array_equal(out_maps_hw2[..., 1][labelled], 3 - out_labels_hw[labelled])


def test_flip_is_exact_and_photometric_ops_leave_labels():
    rgb_hw3, labels_hw = _label_coded_frame()
    config = AugmentConfig(scale_range=(1.0, 1.0), crop_hw=(64, 80), p_flip=1.0, p_photometric=1.0)
    out_rgb_hw3, out_labels_hw = augment(rgb_hw3, labels_hw, np.random.default_rng(0), config)
    np.testing.assert_array_equal(out_labels_hw, labels_hw[:, ::-1])
    assert out_rgb_hw3.dtype == np.uint8 and not np.array_equal(out_rgb_hw3, rgb_hw3[:, ::-1])


@pytest.mark.parametrize('op', ['gamma', 'motion_blur', 'jpeg'])
def test_each_camera_augmentation_changes_the_image_but_not_its_mean_much(op):
    """Gamma, motion blur and JPEG alone (the others switched off): the image changes, its labels
    and its overall brightness stay (a blur and a compression move no content)."""
    rgb_hw3 = (np.random.default_rng(1).random((64, 80, 3)) * 200 + 20).astype(np.uint8)
    labels_hw = np.zeros((64, 80), np.uint8)
    off = {'contrast_range': (1.0, 1.0), 'brightness_range': (0.0, 0.0), 'colour_gain_range': (1.0, 1.0),
           'noise_sigma_range': (0.0, 0.0), 'blur_sigma_range': (1e-3, 1e-3), 'gamma_range': (1.0, 1.0),
           'motion_blur_px_range': (1, 1), 'jpeg_quality_range': (100, 100)}
    on = {'gamma': {'gamma_range': (0.7, 0.7)}, 'motion_blur': {'motion_blur_px_range': (7, 7)},
          'jpeg': {'jpeg_quality_range': (30, 30)}}[op]
    config = AugmentConfig(scale_range=(1.0, 1.0), crop_hw=(64, 80), p_flip=0.0, p_photometric=1.0, **{**off, **on})
    out_rgb_hw3, out_labels_hw = augment(rgb_hw3, labels_hw, np.random.default_rng(0), config)
    plain_hw3, _ = augment(rgb_hw3, labels_hw, np.random.default_rng(0), AugmentConfig(**{**config.__dict__, **off}))
    assert np.abs(out_rgb_hw3.astype(int) - plain_hw3).mean() > 3.0
    assert (out_labels_hw == 0).all()
    if op != 'gamma':
        assert abs(float(out_rgb_hw3.mean()) - float(plain_hw3.mean())) < 3.0


def test_wall_scorer_counts():
    scorer = WallScorer()
    reference_hw = np.array([[2, 2, 0, 1]], np.uint8)
    scorer.add(np.array([[2, 0, 2, 1]], np.uint8), reference_hw)
    scorer.add(np.array([[2, 2, 2, 2]], np.uint8), reference_hw, np.array([[True, True, False, False]]))
    scores = scorer.scores()      # tp 3, fp 1, fn 1
    assert scores.wall_iou == pytest.approx(3 / 5) and scores.wall_f1 == pytest.approx(6 / 8)
    assert scores.n_pixels == 6 and scores.n_frames == 2


def test_network_segmenter_shapes_and_gating(tiny_models_dir, frames):
    segmenter = NetworkSegmenter(load_segmentation_model('tiny', tiny_models_dir))
    frame = frames[0]
    result = segmenter.segment_full(frame.rgb_hw3)
    assert result.labels_hw.shape == (64, 80) and result.labels_hw.dtype == np.uint8
    assert result.wall_probability_hw.shape == (64, 80) and result.geometric_hw is None
    gated = segmenter.segment_full(frame.rgb_hw3, frame.depth_hw, frame.K_33, frame.world_T_cam)
    assert gated.labels_hw.shape == (64, 80) and set(np.unique(gated.labels_hw)) <= {0, 1, 2, 3}
    floor = gated.geometric_hw == 1
    assert (gated.labels_hw[floor] == 1).all()     # geometry wins on level surfaces
    with pytest.raises(InputError, match='K_33 and world_T_cam'):
        segmenter.segment(frame.rgb_hw3, frame.depth_hw)
    with pytest.raises(InputError, match='same size|differ in size'):
        segmenter.segment(frame.rgb_hw3, frame.depth_hw[:32], frame.K_33, frame.world_T_cam)


def _write_bag(path, frames, labels: bool):
    with BagWriter(path) as bag:
        for i, frame in enumerate(frames):
            stamp_ns = 1_000_000_000 + i * 66_000_000
            intrinsics = Intrinsics.from_K(frame.K_33, 80, 64)
            bag.write_msg('/camera/camera_info', stamp_ns, messages.intrinsics_to_camera_info(intrinsics, stamp_ns, 'cam'))
            bag.write_msg('/camera/pose', stamp_ns, messages.matrix_to_pose(frame.world_T_cam, stamp_ns))
            bag.write_msg('/camera/image_raw', stamp_ns, messages.rgb_to_image(frame.rgb_hw3, stamp_ns, 'cam'))
            bag.write_msg('/camera/depth/image_raw', stamp_ns, messages.depth_to_image(frame.depth_hw, stamp_ns, 'cam'))
            if labels:
                bag.write_msg('/groundtruth/labels', stamp_ns, messages.labels_to_image(frame.labels_hw, stamp_ns, 'cam'))
    return path


def _seg_eval(argv):
    parser = argparse.ArgumentParser()
    seg_eval.register(parser.add_subparsers())
    args = parser.parse_args(['seg-eval', *argv])
    return args.func(args)


@pytest.mark.parametrize('labels', [True, False])
def test_seg_eval_cli_json(tmp_path, tiny_models_dir, frames, capsys, labels):
    bag = _write_bag(tmp_path / 'tiny.mcap', frames, labels)
    assert _seg_eval([str(bag), '--models-dir', str(tiny_models_dir), '--model', 'tiny', '--json']) == 0
    result = json.loads(capsys.readouterr().out)
    assert 0.0 <= result['wall_iou'] <= 1.0 and 0.0 <= result['wall_f1'] <= 1.0
    assert result['n_frames'] == 3 and result['mode'] == 'gated'
    assert result['reference'] == ('groundtruth' if labels else 'geometric')
    if labels:       # the geometric labeller against ground truth: a sanity floor
        assert _seg_eval([str(bag), '--mode', 'geometric', '--json']) == 0
        assert json.loads(capsys.readouterr().out)['wall_iou'] > 0.5


def _tiny_training(run_dir: Path, out_dir: Path, **settings) -> PSPNet:
    """Train a few steps on one tiny synthetic room (TrainConfig settings override) and load the export."""
    from perimeter_nodes.core.segmentation.training import TrainConfig, train
    config = TrainConfig(**{'run_dir': run_dir, 'size_wh': (80, 64), 'synthetic_rooms': 1, 'frames_per_room': 2,
                            'val_rooms': 1, 'real_fraction': 0.0, 'batch_size': 2,
                            'augment': AugmentConfig(crop_hw=(48, 64)), **settings})
    train(config, lambda **kwargs: tqdm(disable=True, **kwargs), 'test', out_dir)
    return load_segmentation_model(config.model, out_dir)


def test_training_starts_from_shipped_weights_with_init_from(tmp_path):
    """--init-from: the run starts at the given weights (at learning rate 0 they come out unchanged),
    not at a fresh random initialisation."""
    torch.manual_seed(5)
    start = PSPNet(PRESETS['pspnet_r18']).eval()
    save_segmentation_model(start, 'pspnet_r18', tmp_path / 'start', command='test', seed=5, metrics={}, training={})

    def trained(init_from, out, model='pspnet_r18'):
        return _tiny_training(tmp_path / f'run_{out}', tmp_path / out, model=model, iterations=1, learning_rate=0.0,
                              eval_every=1, init_from=init_from)

    expected = dict(start.named_parameters())
    continued = trained(tmp_path / 'start' / 'pspnet_r18.pt', 'continued')
    manifest = json.loads((tmp_path / 'continued' / 'pspnet_r18.manifest.json').read_text())
    shipped = json.loads((tmp_path / 'start' / 'pspnet_r18.manifest.json').read_text())
    assert manifest['training']['init_from']['sha256'] == shipped['sha256']
    assert all(torch.equal(p, expected[name]) for name, p in continued.named_parameters())
    fresh = trained(None, 'fresh')
    assert not all(torch.equal(p, expected[name]) for name, p in fresh.named_parameters())
    with pytest.raises(ModelError, match='train-seg'):
        trained(tmp_path / 'nowhere.pt', 'missing')
    save_segmentation_model(PSPNet(TINY).eval(), 'tiny', tmp_path / 'start', command='test', seed=0, metrics={},
                            training={})
    with pytest.raises(ConfigError, match='--model'):
        trained(tmp_path / 'start' / 'tiny.pt', 'other_architecture')
    # A network without the decoder starts one with it: all but the decoder (and the old classifier) copied.
    grown = dict(trained(tmp_path / 'start' / 'pspnet_r18.pt', 'grown', 'pspnet_r18_decoder').named_parameters())
    plain = start
    copied = {name: p for name, p in plain.named_parameters() if name in grown}
    assert all(torch.equal(p, grown[name]) for name, p in copied.items())
    assert {name for name in grown if name not in copied} == {n for n in grown if n.startswith('decoder.')}
    layout = [name for name, _ in plain.named_parameters() if name.startswith('layout.')]
    assert len(copied) == len(list(plain.parameters())) - len(layout) - 2      # and the classifier's weight, bias
    # A network without the layout head starts one: everything copied, the layout head fresh.
    classes_only = PSPNet(dataclasses.replace(PRESETS['pspnet_r18'], layout_head=False)).eval()
    save_segmentation_model(classes_only, 'pspnet_r18', tmp_path / 'classes', command='test', seed=5, metrics={},
                            training={})
    with_layout = dict(trained(tmp_path / 'classes' / 'pspnet_r18.pt', 'with_layout').named_parameters())
    old = dict(classes_only.named_parameters())
    assert all(torch.equal(with_layout[name], p) for name, p in old.items())
    assert {name for name in with_layout if name not in old} == {n for n in with_layout if n.startswith('layout.')}
    # ...started as the classes' floor-against-wall log-odds.
    from perimeter_nodes.core.segmentation.training import _load_initial_weights
    grown = PSPNet(PRESETS['pspnet_r18'])
    _load_initial_weights(grown, tmp_path / 'classes' / 'pspnet_r18.pt')
    rgb_b3hw = torch.randn(1, 3, 64, 80)
    with torch.inference_mode():
        logits_b5hw, classes_b4hw = grown.eval()(rgb_b3hw), classes_only(rgb_b3hw)
    torch.testing.assert_close(logits_b5hw[:, :4], classes_b4hw)
    torch.testing.assert_close(logits_b5hw[:, 4], classes_b4hw[:, 1] - classes_b4hw[:, 2], atol=1e-4, rtol=1e-4)


def test_training_the_layout_head_alone_keeps_the_classes_exactly(tmp_path, frames):
    from perimeter_nodes.core.segmentation.training import TrainConfig
    torch.manual_seed(8)
    start = PSPNet(dataclasses.replace(PRESETS['pspnet_r18'], layout_head=False)).eval()
    save_segmentation_model(start, 'pspnet_r18', tmp_path / 'start', command='test', seed=8, metrics={}, training={})
    tuned = _tiny_training(tmp_path / 'run', tmp_path / 'out', iterations=2, learning_rate=1e-2, eval_every=2,
                           init_from=tmp_path / 'start' / 'pspnet_r18.pt', layout_only=True)
    rgb_b3hw = normalize_rgb(torch.from_numpy(frames[0].rgb_hw3)[None])
    with torch.inference_mode():
        assert torch.equal(tuned(rgb_b3hw)[:, :4], start(rgb_b3hw))        # the classes, to the bit
    before = dict(start.state_dict())
    assert all(torch.equal(t, before[name]) for name, t in tuned.state_dict().items() if not name.startswith('layout.'))
    # the classes' score cannot move, so the run is judged by its layout: the export is the best one
    manifest = json.loads((tmp_path / 'out' / 'pspnet_r18.manifest.json').read_text())
    layout_iou = manifest['metrics']['validation']['synthetic']['layout_iou']
    assert 0.0 <= layout_iou <= 1.0
    from perimeter_nodes.core.segmentation.data import read_synthetic_cache
    from perimeter_nodes.core.segmentation.training import SYNTHETIC_VAL_SEED, score_network
    rgb_nhw3, labels_nhw, layout_nhw = read_synthetic_cache(tmp_path / 'run' / f'synthetic_s{SYNTHETIC_VAL_SEED}_80x64')
    assert score_network(tuned, rgb_nhw3, labels_nhw, layout_nhw)[1] == pytest.approx(layout_iou)
    with pytest.raises(ConfigError, match='init_from'):
        TrainConfig(layout_only=True)
    with pytest.raises(ConfigError, match='lacks'):
        TrainConfig(layout_only=True, model='pspnet_r50', init_from=tmp_path / 'start' / 'pspnet_r18.pt')


def test_distillation_loss_is_zero_at_the_teacher_and_pulls_towards_it():
    from perimeter_nodes.core.segmentation.training import distillation_loss
    torch.manual_seed(3)
    teacher_bkhw = torch.randn(2, 4, 5, 6)
    assert distillation_loss(teacher_bkhw, teacher_bkhw).abs().item() < 1e-6
    student_bkhw = torch.randn(2, 4, 5, 6, requires_grad=True)
    loss = distillation_loss(student_bkhw, teacher_bkhw)
    assert loss.item() > 0.1
    loss.backward()
    stepped = distillation_loss(student_bkhw.detach() - 1.0 * student_bkhw.grad, teacher_bkhw)
    assert stepped.item() < loss.item()
    # A constant shift of the logits leaves the distribution, and so the loss, unchanged.
    assert distillation_loss(teacher_bkhw + 3.0, teacher_bkhw).abs().item() < 1e-5


def test_distillation_keeps_the_classes_closer_to_the_start_than_the_labels_do(tmp_path, frames):
    from perimeter_nodes.core.segmentation.training import TrainConfig
    torch.manual_seed(9)
    start = PSPNet(dataclasses.replace(PRESETS['pspnet_r18'], layout_head=False)).eval()
    save_segmentation_model(start, 'pspnet_r18', tmp_path / 'start', command='test', seed=9, metrics={}, training={})
    rgb_b3hw = normalize_rgb(torch.from_numpy(frames[0].rgb_hw3)[None])
    with torch.inference_mode():
        start_probs = start(rgb_b3hw).softmax(dim=1)

    def class_change(distill_weight: float, name: str, freeze_batchnorm: bool = False) -> float:
        tuned = _tiny_training(tmp_path / name, tmp_path / name / 'out', iterations=8, learning_rate=3e-2,
                               eval_every=8, init_from=tmp_path / 'start' / 'pspnet_r18.pt',
                               distill_weight=distill_weight, freeze_batchnorm=freeze_batchnorm)
        with torch.inference_mode():
            return (tuned(rgb_b3hw)[:, :4].softmax(dim=1) - start_probs).abs().mean().item()

    labels_only, distilled = class_change(0.0, 'labels'), class_change(1.0, 'distilled')
    assert distilled < 0.5 * labels_only
    # With the batch-norm statistics frozen too, they come out as they went in.
    class_change(1.0, 'frozen_statistics', freeze_batchnorm=True)
    tuned = load_segmentation_model('pspnet_r18', tmp_path / 'frozen_statistics' / 'out').state_dict()
    statistics = [name for name in start.state_dict() if name.endswith(('running_mean', 'running_var'))]
    assert statistics and all(torch.equal(tuned[name], start.state_dict()[name]) for name in statistics)
    with pytest.raises(ConfigError, match='init_from'):
        TrainConfig(distill_weight=0.5)
    with pytest.raises(ConfigError, match=r'\[0, 1\]'):
        TrainConfig(distill_weight=1.5, init_from=tmp_path / 'start' / 'pspnet_r18.pt')
    with pytest.raises(ConfigError, match='layout_only'):
        TrainConfig(distill_weight=0.5, layout_only=True, init_from=tmp_path / 'start' / 'pspnet_r18.pt')


def test_a_frozen_backbone_keeps_its_weights_and_statistics(tmp_path):
    from perimeter_nodes.core.segmentation.training import TrainConfig
    torch.manual_seed(6)
    start = PSPNet(PRESETS['pspnet_r18']).eval()
    save_segmentation_model(start, 'pspnet_r18', tmp_path / 'start', command='test', seed=6, metrics={}, training={})
    tuned = _tiny_training(tmp_path / 'run', tmp_path / 'out', iterations=2, learning_rate=1e-2, eval_every=1,
                           init_from=tmp_path / 'start' / 'pspnet_r18.pt', freeze_backbone=True).state_dict()
    before = start.state_dict()
    backbone = [name for name in before if name.startswith('backbone.')]
    assert any(name.endswith('running_mean') for name in backbone)
    assert all(torch.equal(tuned[name], before[name]) for name in backbone)       # weights and BN statistics
    assert not all(torch.equal(tuned[name], before[name]) for name in before if name.startswith('head.'))
    with pytest.raises(ConfigError, match='init_from'):
        TrainConfig(freeze_backbone=True)


def test_the_layout_loss_counts_known_pixels_and_weighs_the_walls_foot():
    from perimeter_nodes.core.segmentation.training import layout_loss
    layout_bhw = torch.zeros(1, 8, 8, dtype=torch.int64)
    layout_bhw[:, 4:] = 1                              # the empty room's floor: the lower half
    right = torch.where(layout_bhw == 1, 5.0, -5.0).float()
    assert layout_loss(right, layout_bhw, 3.0, 1) < 0.01
    wrong_far = right.clone()
    wrong_far[:, 7, 0] = -5.0                          # one pixel wrong far from the edge
    wrong_near = right.clone()
    wrong_near[:, 4, 0] = -5.0                         # one pixel wrong at the edge
    assert layout_loss(wrong_near, layout_bhw, 3.0, 1) > 2 * layout_loss(wrong_far, layout_bhw, 3.0, 1)
    unknown = torch.full_like(layout_bhw, IGNORE_LABEL)
    assert layout_loss(-right, unknown, 3.0, 1) == 0.0          # real frames: no layout to learn from
    half_known = layout_bhw.clone()
    half_known[:, :, 4:] = IGNORE_LABEL
    assert torch.isclose(layout_loss(right, half_known, 1.0, 0), layout_loss(right[..., :4], layout_bhw[..., :4], 1.0, 0))


def test_a_layout_network_gives_the_empty_floor_beside_its_classes(tmp_path, frames):
    torch.manual_seed(3)
    save_segmentation_model(PSPNet(dataclasses.replace(TINY, layout_head=True)).eval(), 'tiny_layout', tmp_path,
                            command='test', seed=0, metrics={}, training={})
    segmenter = NetworkSegmenter(load_segmentation_model('tiny_layout', tmp_path))
    frame = frames[0]
    result = segmenter.segment_full(frame.rgb_hw3)
    assert result.layout_floor_hw.shape == (64, 80) and result.layout_floor_hw.dtype == bool
    assert segmenter.probabilities(frame.rgb_hw3).shape == (64, 80, 4)
    assert np.allclose(segmenter.probabilities(frame.rgb_hw3).sum(axis=-1), 1.0, atol=1e-4)
    outputs_hw5 = segmenter.outputs(frame.rgb_hw3)
    assert outputs_hw5.shape == (64, 80, 5) and np.array_equal(result.layout_floor_hw, outputs_hw5[..., 4] > 0.5)
    assert segmenter.segment_full(frame.rgb_hw3, frame.depth_hw, frame.K_33, frame.world_T_cam).layout_floor_hw \
        is not None


def test_boundary_weighted_loss_weighs_mistakes_at_class_boundaries():
    from perimeter_nodes.core.segmentation.training import boundary_weighted_loss
    labels_bhw = torch.full((1, 8, 12), 2, dtype=torch.int64)
    labels_bhw[:, 5:] = 1                                        # wall above floor: boundary between rows 4 and 5
    labels_bhw[:, :, 0] = IGNORE_LABEL
    right_b4hw = 8.0 * torch.nn.functional.one_hot(labels_bhw.clamp(max=3), 4).permute(0, 3, 1, 2).float()
    plain = torch.nn.functional.cross_entropy(right_b4hw, labels_bhw, ignore_index=IGNORE_LABEL)
    assert boundary_weighted_loss(right_b4hw, labels_bhw, 1.0, 2) == pytest.approx(plain.item())

    def wrong_at(row):
        logits_b4hw = right_b4hw.clone()
        logits_b4hw[0, :, row, 6] = torch.tensor([0.0, 8.0, 0.0, 0.0]) if row < 5 else torch.tensor([0, 0, 8.0, 0])
        return boundary_weighted_loss(logits_b4hw, labels_bhw, 3.0, 2).item()

    assert wrong_at(4) > 2.0 * wrong_at(0)       # a mistake at the contact costs more than one far from it


def test_class_weights_weigh_each_pixel_by_its_true_class():
    from perimeter_nodes.core.segmentation.training import boundary_weighted_loss
    labels_bhw = torch.full((1, 8, 12), 1, dtype=torch.int64)    # floor
    labels_bhw[:, :, 6:] = 0                                     # furniture on the right half
    right_b4hw = 8.0 * torch.nn.functional.one_hot(labels_bhw, 4).permute(0, 3, 1, 2).float()
    weights = (2.0, 1.0, 1.0, 1.0)
    base = boundary_weighted_loss(right_b4hw, labels_bhw, 1.0, 2, weights).item()

    def extra_cost_of_mistake_at(col, predicted):
        logits_b4hw = right_b4hw.clone()
        logits_b4hw[0, :, 2, col] = 8.0 * torch.nn.functional.one_hot(torch.tensor(predicted), 4).float()
        return boundary_weighted_loss(logits_b4hw, labels_bhw, 1.0, 2, weights).item() - base

    # furniture read as floor costs twice what floor read as furniture does
    assert extra_cost_of_mistake_at(9, 1) == pytest.approx(2.0 * extra_cost_of_mistake_at(2, 0), rel=1e-4)
    assert boundary_weighted_loss(right_b4hw, labels_bhw, 1.0, 2, (1.0,) * 4).item() == pytest.approx(
        boundary_weighted_loss(right_b4hw, labels_bhw, 1.0, 2).item())

def test_pseudo_label_cache_is_rebuilt_when_the_capture_readers_change(tmp_path, monkeypatch):
    calls = []

    def labelled(fmt, folder, width, height):
        calls.append(fmt)
        frame = LabelledFrame(np.full((height, width, 3), len(calls), np.uint8), np.zeros((height, width), np.uint8),
                              np.ones((height, width), np.float32), np.eye(3), np.eye(4))
        return {split: [frame] for split in ('train', 'val', 'test')}

    monkeypatch.setattr(seg_data, 'pseudo_labelled_capture', labelled)
    cache = tmp_path / 'pseudo.npz'
    first = seg_data.cached_pseudo_labels(cache, '7scenes', tmp_path, 8, 6)
    again = seg_data.cached_pseudo_labels(cache, '7scenes', tmp_path, 8, 6)
    assert len(calls) == 1 and again.keys() == first.keys()
    assert np.array_equal(again['test_rgb_nhw3'], first['test_rgb_nhw3'])
    assert (again['train_layout_nhw'] == IGNORE_LABEL).all()       # no layout: not known
    monkeypatch.setattr(seg_data, 'READER_VERSION', seg_data.READER_VERSION + 1)
    rebuilt = seg_data.cached_pseudo_labels(cache, '7scenes', tmp_path, 8, 6)
    assert len(calls) == 2 and rebuilt['test_rgb_nhw3'][0, 0, 0, 0] == 2
    monkeypatch.setattr(seg_data, 'PSEUDO_CACHE_VERSION', seg_data.PSEUDO_CACHE_VERSION + 1)
    seg_data.cached_pseudo_labels(cache, '7scenes', tmp_path, 8, 6)
    assert len(calls) == 3


def test_real_frames_get_the_layout_of_the_room_their_first_half_closes(monkeypatch):
    """A capture's layout target comes from its own RGB-D perimeter: on a synthetic room posing as
    a capture, it is the room's true empty floor wherever it is known."""
    true = list(synthetic_frames(41, 1, 48, 160, 128))
    capture = [PosedFrame(i * 33_000_000, f.rgb_hw3, Intrinsics.from_K(f.K_33, 160, 128), f.world_T_cam, f.depth_hw)
               for i, f in enumerate(true)]
    monkeypatch.setattr(seg_data, 'iter_capture', lambda fmt, folder: iter(capture))
    splits = seg_data.pseudo_labelled_capture('7scenes', Path('room'), 160, 128)
    held_out = [f for i, f in enumerate(true) if seg_data.real_split_of(i, len(true)) == 'test']
    known = agree = 0
    for frame, truth in zip(splits['test'], held_out):
        known_hw = frame.layout_hw != IGNORE_LABEL
        known += int(known_hw.sum())
        agree += int((frame.layout_hw == truth.layout_hw)[known_hw].sum())
    assert known > 0.8 * len(held_out) * 160 * 128 and agree > 0.97 * known


def test_contact_scorer_reads_the_wall_foot_like_the_floor_scan():
    from perimeter_nodes.core.segmentation.evaluation import ContactScorer
    reference_hw = np.full((40, 30), 2, np.uint8)          # wall above, floor below row 25 in every column
    reference_hw[25:] = 1
    reference_hw[20:, 20:] = 0                              # a chest on the floor in columns 20-29
    reference_hw[35:, 20:] = 1
    predicted_hw = reference_hw.copy()
    predicted_hw[24, :10] = 1                               # contact 1 px low in columns 0-9: within tolerance
    predicted_hw[22:25, 10:20] = 1                          # 3 px low in columns 10-19: missed
    predicted_hw[20:35, 20:] = 2                            # the chest read as wall: false contacts
    scorer = ContactScorer(tolerance_px=2.0)
    scorer.add(predicted_hw, reference_hw)
    scores = scorer.scores()
    assert scores.n_reference == 20
    assert scores.recall == pytest.approx(0.5)
    assert scores.median_error_px == pytest.approx(2.0)      # ten errors of 1 px, ten of 3 px
    assert scores.false_rate == pytest.approx(10 / 30)



def test_range_contact_scorer_checks_each_contact_against_the_sensor_depth():
    from perimeter_nodes.core.segmentation.evaluation import RangeContactScorer, reference_floor_z
    # a level camera 1.5 m above the floor looking along world +x at a wall 3 m away (f = 20 px):
    # rows from 30 down see the floor (the ray meets it nearer than 3 m), rows above see the wall
    h, w, f, cx, cy = 40, 30, 20.0, 14.5, 19.5
    K_33 = np.array([[f, 0, cx], [0, f, cy], [0, 0, 1.0]])
    world_T_cam = np.eye(4)
    world_T_cam[:3, :3] = np.array([[0, 0, 1.0], [-1.0, 0, 0], [0, -1.0, 0]])    # columns: cam x, y, z in world
    world_T_cam[:3, 3] = [0, 0, 1.5]
    rows_h = np.arange(h, dtype=float)
    depth_hw = np.where(rows_h[:, None] >= 30, 1.5 * f / np.maximum(rows_h[:, None] - cy, 1e-6), 3.0)
    depth_hw = np.repeat(depth_hw, w, axis=1).astype(np.float32)
    reference_hw = np.where(rows_h[:, None] >= 30, 1, 2).repeat(w, axis=1).astype(np.uint8)
    assert reference_floor_z(reference_hw[None], depth_hw[None], K_33[None], world_T_cam[None]) == \
        pytest.approx(0.0, abs=1e-6)
    predicted_hw = reference_hw.copy()
    predicted_hw[28:30, 15:] = 1                            # the contact 2 rows high: 3.75 m, 25 % too far
    depth_hw[:, 25:] = 0          # no sensor depth in the last five columns (column 25's window reaches 24)
    scorer = RangeContactScorer(floor_z_m=0.0, tolerance=0.1)
    scorer.add(predicted_hw, depth_hw, K_33, world_T_cam)
    scores = scorer.scores()
    assert scores.n_checked == 26 and scores.contacts_per_frame == 30
    assert scores.within_tolerance == pytest.approx(15 / 26)
    assert scores.median_error == pytest.approx(0.0, abs=1e-6)
    # the layout's floor reaches 2.73 m in columns 0-9 (the 3 m contacts there are more than 0.1 m
    # beyond it) and 3 m elsewhere (the 3.75 m contacts of columns 15-29 are too): 10-14 stand
    layout_hw = np.repeat(rows_h[:, None] >= 31, w, axis=1)
    layout_hw[30, 10:] = True
    with_layout = RangeContactScorer(floor_z_m=0.0, tolerance=0.1)
    with_layout.add(predicted_hw, depth_hw, K_33, world_T_cam, layout_hw)
    assert with_layout.scores().contacts_per_frame == 5 and with_layout.scores().within_tolerance == 1.0
    with pytest.raises(InputError, match='no frames'):
        RangeContactScorer(0.0).scores()
    no_contact = RangeContactScorer(floor_z_m=0.0)
    no_contact.add(np.full_like(reference_hw, 2), depth_hw, K_33, world_T_cam)     # all wall: nothing read
    empty = no_contact.scores()
    assert empty.n_checked == 0 and empty.contacts_per_frame == 0 and np.isnan(empty.within_tolerance)


def test_training_batches_carry_the_real_frames_layout(tmp_path, monkeypatch):
    """Real crops bring their capture's layout target to the layout loss, not an unknown one."""
    from perimeter_nodes.core.segmentation import training
    h, w = 64, 80

    def pseudo(cache_path, fmt, folder, width, height):
        arrays = {}
        for split in ('train', 'val'):
            arrays[f'{split}_rgb_nhw3'] = np.full((2, h, w, 3), 90, np.uint8)
            arrays[f'{split}_labels_nhw'] = np.full((2, h, w), 3, np.uint8)       # all ceiling: tells them apart
            arrays[f'{split}_layout_nhw'] = np.zeros((2, h, w), np.uint8)
            arrays[f'{split}_layout_nhw'][:, h // 2:] = 1
        return arrays

    monkeypatch.setattr(training, 'cached_pseudo_labels', pseudo)
    config = training.TrainConfig(run_dir=tmp_path, size_wh=(w, h), synthetic_rooms=1, frames_per_room=2, val_rooms=1,
                                  real_captures=(('7scenes', str(tmp_path / 'capture')),), real_fraction=0.5,
                                  batch_size=4, augment=AugmentConfig(crop_hw=(48, 64)))
    pools = training._Pools(config, lambda **kwargs: tqdm(disable=True, **kwargs))
    _, labels_bhw, layout_bhw = pools.batch(config, np.random.default_rng(0))
    real_b = ((labels_bhw == 3) | (labels_bhw == IGNORE_LABEL)).flatten(1).all(dim=1)
    assert real_b.sum() == 2
    for labels_hw, layout_hw in zip(labels_bhw[real_b], layout_bhw[real_b]):
        seen_hw = labels_hw != IGNORE_LABEL
        assert {0, 1} <= set(layout_hw[seen_hw].unique().tolist()) <= {0, 1}
