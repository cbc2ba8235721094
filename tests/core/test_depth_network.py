"""The MVDepthNet-style depth network: shapes, confidence masking, weight loading, training data and a
resumable, deterministic training run (tiny sizes: seconds, not the shipped model)."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from perimeter_nodes.core.depth import NetworkDepthConfig, make_depth_estimator
from perimeter_nodes.core.depth.network import MVDepthNet, MVDepthNetConfig, estimate_depth_network
from perimeter_nodes.core.depth.network_data import SampleConfig, room_samples
from perimeter_nodes.core.depth.network_training import DepthTrainConfig, depth_loss, train
from perimeter_nodes.core.depth.weights import load_depth_model
from perimeter_nodes.core.errors import ConfigError, InputError, ModelError
from perimeter_nodes.core.types import Intrinsics, PosedFrame
from perimeter_nodes.core.weights import save_model

torch.set_num_threads(1)
TINY = MVDepthNetConfig(n_planes=8, base_channels=4, working_width=40)


def _frames(n: int) -> list[PosedFrame]:
    rng = np.random.default_rng(0)
    intrinsics = Intrinsics(50.0, 50.0, 39.5, 29.5, 80, 60)
    frames = []
    for i in range(n):
        world_T_cam = np.eye(4)
        world_T_cam[0, 3] = 0.05 * i
        frames.append(PosedFrame(i, rng.integers(0, 255, (60, 80, 3), dtype=np.uint8), intrinsics, world_T_cam))
    return frames


@pytest.mark.parametrize('height, width', [(120, 160), (30, 40), (37, 53)])
def test_outputs_are_in_range_at_every_scale(height, width):
    model = MVDepthNet(TINY).eval()
    with torch.inference_mode():
        inverse_depths, log_b = model(torch.randn(2, 3, height, width), torch.rand(2, 8, height, width),
                                      torch.rand(2, 1, height, width))
    assert log_b.shape == (2, 1, height, width)
    for scale, inverse_b1hw in enumerate(inverse_depths):
        assert inverse_b1hw.shape == (2, 1, -(-height // 2 ** scale), -(-width // 2 ** scale))
        assert float(inverse_b1hw.min()) >= 1.0 / TINY.z_max_m - 1e-6
        assert float(inverse_b1hw.max()) <= 1.0 / TINY.z_min_m + 1e-6


def test_estimate_leaves_uncertain_pixels_empty():
    model = MVDepthNet(TINY).eval()
    ref, *neighbours = _frames(3)
    with torch.no_grad():        # a head bias that predicts an error of e^-1 ~ 0.37 everywhere
        model.predict[-1].weight.zero_()
        model.predict[-1].bias.copy_(torch.tensor([0.0, -1.0]))
    estimate = estimate_depth_network(ref, neighbours, model, config=NetworkDepthConfig(max_log_error=0.5))
    assert estimate.depth_hw.shape == (30, 40) and estimate.intrinsics.width == 40
    assert np.all(estimate.depth_hw > 0) and np.allclose(estimate.confidence_hw, np.exp(-np.exp(-1.0) / 0.5))
    strict = estimate_depth_network(ref, neighbours, model, config=NetworkDepthConfig(max_log_error=0.3))
    assert not np.any(strict.depth_hw) and not np.any(strict.confidence_hw)
    with pytest.raises(InputError, match='at least one neighbour'):
        estimate_depth_network(ref, [], model)


def test_loader_checks_the_hash_and_the_architecture(tmp_path):
    model = MVDepthNet(TINY).eval()
    save_model(model, 'tiny', tmp_path, TINY.as_dict(), command='test', seed=0)
    loaded = load_depth_model('tiny', tmp_path)
    assert not loaded.training and loaded.config == TINY
    for name, tensor in model.state_dict().items():
        assert torch.equal(tensor, loaded.state_dict()[name])
    with pytest.raises(ModelError, match='not found'):
        load_depth_model('absent', tmp_path)
    weights = tmp_path / 'tiny.pt'
    weights.write_bytes(weights.read_bytes()[:-10] + b'0123456789')
    with pytest.raises(ModelError, match='corrupt'):
        load_depth_model('tiny', tmp_path)
    save_model(model, 'tiny', tmp_path, TINY.as_dict(), command='test', seed=0)
    manifest_path = tmp_path / 'tiny.manifest.json'
    manifest = json.loads(manifest_path.read_text())
    manifest['architecture']['base_channels'] = 8
    manifest_path.write_text(json.dumps(manifest))
    with pytest.raises(ModelError, match='do not belong together'):
        load_depth_model('tiny', tmp_path)


def test_make_depth_estimator_network(tmp_path, monkeypatch):
    save_model(MVDepthNet(TINY).eval(), 'tiny', tmp_path, TINY.as_dict(), command='test', seed=0)
    monkeypatch.setenv('PERIMETER_MODELS_DIR', str(tmp_path))
    ref, *neighbours = _frames(2)
    estimate = make_depth_estimator('network', NetworkDepthConfig(max_log_error=1.0), model_name='tiny')(ref, neighbours)
    assert estimate.depth_hw.shape == (30, 40)
    with pytest.raises(ConfigError, match='NetworkDepthConfig'):
        make_depth_estimator('network', object())
    with pytest.raises(ModelError):
        make_depth_estimator('network', model_name='absent')


def test_room_samples_match_the_node_policy():
    samples = room_samples(11, SampleConfig(n_frames=60, working_width=80))
    n = len(samples['rgb_nhw3'])
    assert n >= 5 and samples['rgb_nhw3'].shape[1:] == (60, 80, 3)
    assert samples['gray_nmhw'].shape == (n, 4, 60, 80) and samples['poses_nm44'].shape == (n, 5, 4, 4)
    assert np.all((samples['n_neighbours_n'] >= 1) & (samples['n_neighbours_n'] <= 4))
    for i in range(n):
        k = samples['n_neighbours_n'][i]
        baselines_m = np.linalg.norm(samples['poses_nm44'][i, 1:k + 1, :3, 3] - samples['poses_nm44'][i, 0, :3, 3],
                                     axis=1)
        assert np.all((baselines_m >= 0.02) & (baselines_m <= 0.3))          # NeighbourConfig limits
        assert not np.any(samples['gray_nmhw'][i, k:])                       # unused slots are empty
    depth_nhw = samples['depth_nhw']
    assert np.median(depth_nhw[depth_nhw > 0]) > 0.5 and samples['K_n33'][0, 0, 0] > 0


def test_loss_is_zero_only_for_the_true_depth():
    depth = torch.full((1, 1, 16, 16), 2.0)
    exact = [torch.full((1, 1, 16 // 2 ** s, 16 // 2 ** s), 0.5) for s in range(4)]
    wrong = [t * 1.2 for t in exact]
    log_b = torch.full((1, 1, 16, 16), -3.0)
    assert float(depth_loss(exact, log_b, depth, TINY, 0.0)) == pytest.approx(0.0, abs=1e-6)
    assert float(depth_loss(wrong, log_b, depth, TINY, 0.0)) > 0.1
    assert float(depth_loss(exact, log_b, torch.zeros_like(depth), TINY, 0.0)) == 0.0   # no valid pixel


def test_training_resumes_to_the_same_weights(tmp_path):
    def config(run_dir, steps):
        return DepthTrainConfig(run_dir=str(run_dir), n_train_rooms=1, n_val_rooms=1, frames_per_room=40, steps=steps,
                                batch_size=2, val_every=2, val_samples=2, warmup_steps=1, base_channels=4,
                                working_width=40, bf16=False, device='cpu')
    straight = train(config(tmp_path / 'a', 4), 'test', tmp_path / 'models_a')
    train(config(tmp_path / 'b', 2), 'test', None)
    resumed = train(config(tmp_path / 'b', 4), 'test', tmp_path / 'models_b')
    assert [h['step'] for h in resumed['history']] == [2, 4]
    assert resumed['history'][-1]['train_loss'] == pytest.approx(straight['history'][-1]['train_loss'], rel=1e-5)
    a, b = (load_depth_model('mvdepthnet', tmp_path / f'models_{x}') for x in 'ab')
    for name, tensor in a.state_dict().items():
        assert torch.allclose(tensor, b.state_dict()[name])
    manifest = json.loads((tmp_path / 'models_a' / 'mvdepthnet.manifest.json').read_text())
    assert manifest['command'] == 'test' and manifest['seed'] == 0 and 'validation' in manifest['metrics']


class _Planted:
    """A pickle payload: unpickling it would create the file `path` (a stand-in for running code)."""

    def __init__(self, path):
        self.path = path

    def __reduce__(self):
        return (type(self.path).touch, (self.path,))


def test_a_planted_checkpoint_is_refused_and_never_run(tmp_path):
    """A checkpoint in the run directory that holds an arbitrary object is refused with a message
    that says what to do, and the object's code does not run (the three trainers resume through
    core.weights.load_checkpoint)."""
    from perimeter_nodes.core.weights import load_checkpoint
    ran = tmp_path / 'payload_ran'
    planted = tmp_path / 'run' / 'checkpoint.pt'
    planted.parent.mkdir()
    torch.save({'model': {}, 'step': 1, 'payload': _Planted(ran)}, planted)
    with pytest.raises(ModelError, match='delete it'):
        load_checkpoint(planted)
    config = DepthTrainConfig(run_dir=str(planted.parent), n_train_rooms=1, n_val_rooms=1, frames_per_room=40,
                              steps=2, batch_size=2, val_every=2, val_samples=2, warmup_steps=1,
                              base_channels=4, working_width=40, bf16=False, device='cpu')
    with pytest.raises(ModelError, match='not a plain checkpoint'):
        train(config, 'test', None)
    assert not ran.exists()
