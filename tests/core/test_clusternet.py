"""ClusterNet: loss properties, vectorisation, shapes, weights loading, and the shipped model."""
import hashlib
import json
import shutil

import numpy as np
import pytest
import torch

from perimeter_nodes.core.clusternet import ClusterNetClusterer
from perimeter_nodes.core.clusternet.clusterer import split_contiguous
from perimeter_nodes.core.clusternet.clusternet import ClusterNet, labels_from_logits, normalise_points
from perimeter_nodes.core.clusternet.loss import clusternet_loss, plane_distances
from perimeter_nodes.core.clusternet.weights import MANIFEST_FILE, MODEL_FILE, load_clusternet, model_files
from perimeter_nodes.core.errors import ModelError
from perimeter_nodes.core.perimeter.clustering import make_clusterer


def _two_planes(gap_m: float, n_per_plane: int = 20) -> tuple[torch.Tensor, torch.Tensor]:
    """Points (1, 2m, 3) on the planes x = 0 (normal +x) and x = gap_m (normal -x), facing each other."""
    rng = np.random.default_rng(0)
    yz_m2 = rng.uniform(0.0, 3.0, size=(2 * n_per_plane, 2))
    x_m = np.repeat([0.0, gap_m], n_per_plane)
    points = np.column_stack([x_m, yz_m2])
    normals = np.zeros_like(points)
    normals[:, 0] = np.repeat([1.0, -1.0], n_per_plane)
    return torch.tensor(points[None], dtype=torch.float32), torch.tensor(normals[None], dtype=torch.float32)


def _confident_logits(labels_n: list[int], n_channels: int) -> torch.Tensor:
    logits = torch.full((1, len(labels_n), n_channels), -30.0)
    logits[0, torch.arange(len(labels_n)), torch.tensor(labels_n)] = 30.0
    return logits


def test_loss_is_zero_on_one_plane_and_positive_across_two():
    points, normals = _two_planes(gap_m=0.0)
    one_cluster = _confident_logits([0] * points.shape[1], 5)
    assert clusternet_loss(one_cluster, points, normals).total.item() == pytest.approx(0.0, abs=1e-6)

    points, normals = _two_planes(gap_m=0.5)
    merged = clusternet_loss(one_cluster, points, normals)
    separated = clusternet_loss(_confident_logits([0] * 20 + [1] * 20, 5), points, normals)
    assert merged.cluster.item() > 0.2
    assert separated.total.item() == pytest.approx(0.0, abs=1e-6)


def test_regulariser_penalises_the_no_plane_channel():
    points, normals = _two_planes(gap_m=0.5)
    no_plane = clusternet_loss(_confident_logits([4] * 40, 5), points, normals)
    assert no_plane.cluster.item() == pytest.approx(0.0, abs=1e-6)
    assert no_plane.reg.item() > 10.0


def test_vectorised_loss_matches_a_double_loop():
    torch.manual_seed(0)
    n, k, cap_m = 7, 3, 1.0
    points = torch.randn(1, n, 3, dtype=torch.float64) * 2.0
    normals = torch.nn.functional.normalize(torch.randn(1, n, 3, dtype=torch.float64), dim=2)
    logits = torch.randn(1, n, k + 1, dtype=torch.float64)
    probs = torch.softmax(logits[0], dim=1)
    x, nn_ = points[0], normals[0]
    pair_sum = 0.0
    for i in range(n):
        for j in range(i + 1, n):
            d = min(abs(float((x[i] - x[j]) @ nn_[i])), cap_m) + min(abs(float((x[j] - x[i]) @ nn_[j])), cap_m)
            pair_sum += float(probs[i, :k] @ probs[j, :k]) * d
    reg = float(-torch.log(probs[:, :k].sum(dim=1)).mean())
    loss = clusternet_loss(logits, points, normals, beta=1.0, cap_m=cap_m)
    assert loss.cluster.item() == pytest.approx(pair_sum / (n * (n - 1) / 2), rel=1e-9)
    assert loss.reg.item() == pytest.approx(reg, rel=1e-9)
    distances = plane_distances(points, normals, cap_m)[0]
    assert torch.allclose(distances, distances.T) and torch.all(distances.diagonal() == 0)


def test_output_shapes_and_labels():
    model = ClusterNet(n_clusters=16).eval()
    with torch.inference_mode():
        logits = model(normalise_points(torch.randn(2, 300, 2) * 3.0 + 5.0))
    assert logits.shape == (2, 300, 17)
    labels = labels_from_logits(_confident_logits([0, 3, 4, 4], 5)[0])
    assert labels.tolist() == [0, 3, -1, -1]


def test_normalisation_is_invariant_to_position_and_scale():
    points = torch.rand(1, 50, 2)
    assert torch.allclose(normalise_points(points), normalise_points(points * 7.0 + 3.0), atol=1e-5)
    assert torch.all(normalise_points(points)[..., 2] == 0)


def test_split_contiguous_cuts_collinear_walls():
    t_m = np.concatenate([np.linspace(0.0, 2.0, 30), np.linspace(3.0, 5.0, 30)])
    points_n2 = np.column_stack([t_m, np.zeros_like(t_m)])
    labels = split_contiguous(points_n2, np.zeros(60, dtype=np.int64), gap_m=0.4, min_points=10)
    assert set(labels[:30]) == {0} and set(labels[30:]) == {1}


def _write_model(folder, corrupt: bool = False):
    torch.manual_seed(0)
    weights = folder / MODEL_FILE
    torch.save(ClusterNet(n_clusters=4).state_dict(), weights)
    manifest = {'sha256': hashlib.sha256(weights.read_bytes()).hexdigest(), 'n_clusters': 4}
    (folder / MANIFEST_FILE).write_text(json.dumps(manifest))
    if corrupt:
        data = bytearray(weights.read_bytes())
        data[len(data) // 2] ^= 0xFF
        weights.write_bytes(bytes(data))


def test_loader_accepts_a_good_file_and_rejects_corrupt_or_missing_ones(tmp_path):
    good, bad, empty = tmp_path / 'good', tmp_path / 'bad', tmp_path / 'empty'
    for folder in (good, bad, empty):
        folder.mkdir()
    _write_model(good)
    assert not load_clusternet(model_files(good)).training
    _write_model(bad, corrupt=True)
    with pytest.raises(ModelError, match='corrupt'):
        load_clusternet(model_files(bad))
    with pytest.raises(ModelError, match='missing'):
        load_clusternet(model_files(empty))


def test_clusternet_is_registered():
    assert isinstance(make_clusterer('clusternet'), ClusterNetClusterer)


def test_shipped_model_separates_parallel_walls_half_a_metre_apart():
    """A 6 x 4 m rectangle whose south wall has a 3 m parallel face 0.5 m in front of it (a
    furniture front): the face and the wall behind it must fall into different clusters far more
    often than random labels with the same cluster sizes would put them."""
    rng = np.random.default_rng(1)
    corners = np.array([[0.0, 0.0], [6.0, 0.0], [6.0, 4.0], [0.0, 4.0]])
    walls = [(corners[i], corners[(i + 1) % 4]) for i in range(4)] + [(np.array([1.5, 0.5]), np.array([4.5, 0.5]))]
    lengths = np.array([np.linalg.norm(b - a) for a, b in walls])
    counts = np.round(1280 * lengths / lengths.sum()).astype(int)
    counts[0] += 1280 - counts.sum()
    points, wall_of_point = [], []
    for w, ((a, b), count) in enumerate(zip(walls, counts)):
        points.append(a + rng.random((count, 1)) * (b - a) + rng.normal(0.0, 0.01, (count, 2)))
        wall_of_point += [w] * count
    points_n2, wall_of_point = np.vstack(points), np.array(wall_of_point)
    labels = make_clusterer('clusternet').cluster(points_n2, rng)
    face = wall_of_point == 4
    behind = (wall_of_point == 0) & (points_n2[:, 0] > 1.5) & (points_n2[:, 0] < 4.5)
    same_across = np.mean(labels[face][:, None] == labels[behind][None, :])
    shuffled = rng.permutation(labels[face | behind])
    n_face = int(face.sum())
    same_chance = np.mean(shuffled[:n_face][:, None] == shuffled[n_face:][None, :])
    assert same_across < 0.7 * same_chance


def test_recovery_finds_a_wall_among_unclustered_points_and_leaves_scatter_alone():
    """Labels that cover only the long wall of a corner: the short wall's points, left on no
    cluster, become a new cluster; random scatter does not."""
    from perimeter_nodes.core.clusternet.clusterer import recover_leftovers
    from perimeter_nodes.core.perimeter.clustering import RansacLineClusterer
    rng = np.random.default_rng(0)
    long_wall = np.column_stack([rng.uniform(0.0, 5.0, 200), rng.normal(0.0, 0.01, 200)])
    short_wall = np.column_stack([rng.normal(0.0, 0.01, 40), rng.uniform(0.2, 1.2, 40)])
    scatter = rng.uniform([1.0, 1.5], [4.0, 3.5], size=(30, 2))
    points_n2 = np.vstack([long_wall, short_wall, scatter])
    labels_n = np.concatenate([np.zeros(200, dtype=np.int64), np.full(70, -1)])
    recovered = recover_leftovers(points_n2, labels_n, RansacLineClusterer(min_points=20, min_length_m=0.6),
                                  np.random.default_rng(1))
    assert (recovered[:200] == 0).all()
    short_labels = recovered[200:240]
    assert np.mean(short_labels == 1) > 0.9
    assert (recovered[240:] == -1).mean() > 0.9
    nothing_left = recover_leftovers(points_n2[:200], labels_n[:200], RansacLineClusterer(), np.random.default_rng(1))
    assert np.array_equal(nothing_left, labels_n[:200])


def test_training_fine_tunes_from_given_weights_and_records_both_commands(tmp_path):
    """A tiny run from scratch (base and extra chain / L / T / U clouds), exported; a fine-tune of
    its export starts from exactly those weights and its manifest lists both commands."""
    from perimeter_nodes.core.clusternet.data import EXTRA_SEED_START, extra_kind
    from perimeter_nodes.core.clusternet.training import TrainConfig, _initial_weights, export_best, train

    def no_bar(iterable=None, total=None, initial=0):
        class Bar:
            def update(self, n): pass
            def set_postfix(self, **kw): pass
            def close(self): pass
        return iter(iterable) if iterable is not None else Bar()

    small = dict(n_train=3, n_val=2, n_extra_train=3, n_extra_val=1, steps=2, batch_size=2, train_points=64,
                 val_every=2, val_subset=3, n_clusters=4, warmup_steps=1, bf16=False)
    assert {extra_kind(EXTRA_SEED_START + j) for j in range(6)} == {'chain', 'L', 'T', 'U'}
    train(TrainConfig(**small), tmp_path / 'a', 'perimeter train-clusternet A', 'cpu', no_bar, log=lambda line: None)
    first = export_best(tmp_path / 'a', tmp_path / 'a' / 'models', 'cpu', log=lambda line: None)
    assert first['training_commands'] == ['perimeter train-clusternet A'] and 'init_from' not in first
    init = str(tmp_path / 'a' / 'models' / MODEL_FILE)
    tuned_config = TrainConfig(**small, init_from=init, lr=1e-4)
    model = ClusterNet(n_clusters=4)
    _initial_weights(model, tuned_config, 'cpu')
    shipped = torch.load(init, weights_only=True)
    assert all(torch.equal(v, shipped[k]) for k, v in model.state_dict().items())
    shutil.copytree(tmp_path / 'a' / 'data', tmp_path / 'b' / 'data')          # same clouds, generated once
    train(tuned_config, tmp_path / 'b', 'perimeter train-clusternet B', 'cpu', no_bar, log=lambda line: None)
    tuned = export_best(tmp_path / 'b', tmp_path / 'b' / 'models', 'cpu', log=lambda line: None)
    assert tuned['training_commands'] == ['perimeter train-clusternet A', 'perimeter train-clusternet B']
    assert tuned['init_from']['sha256'] == first['sha256']
    assert tuned['validation']['n_clouds'] == 3 and 'v2' in tuned['data_version']
    with pytest.raises(Exception, match='init-from'):
        _initial_weights(model, TrainConfig(**small, init_from=str(tmp_path / 'missing.pt')), 'cpu')
