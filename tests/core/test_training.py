"""The trainers' shared scaffold: schedules, device, resumable checkpoints."""
import pytest
import torch

from perimeter_nodes.core.errors import ConfigError
from perimeter_nodes.core.training import RunCheckpoint, learning_rate, set_learning_rate, training_device


def test_schedules_warm_up_then_decay_to_zero():
    cosine = [learning_rate(s, 100, 1e-3, 10, 'cosine') for s in range(100)]
    assert cosine[0] == pytest.approx(1e-4) and cosine[9] == pytest.approx(1e-3)
    assert all(a >= b for a, b in zip(cosine[9:], cosine[10:])) and cosine[-1] < 1e-6
    poly = [learning_rate(s, 100, 1e-3, 10, 'poly') for s in range(100)]
    assert poly[0] == pytest.approx(1e-4 * 1.0) and max(poly) <= 1e-3 and poly[-1] < 2e-5
    with pytest.raises(ConfigError, match='unknown learning-rate schedule'):
        learning_rate(0, 10, 1e-3, schedule='step')


def test_device_auto_is_cuda_only_where_present():
    assert training_device('auto').type == ('cuda' if torch.cuda.is_available() else 'cpu')
    assert training_device('cpu') == torch.device('cpu')


def test_a_checkpoint_resumes_the_same_run_and_refuses_another(tmp_path):
    model = torch.nn.Linear(3, 2)
    optimizer = torch.optim.AdamW(model.parameters(), lr=1e-3)
    model(torch.ones(1, 3)).sum().backward()
    optimizer.step()
    checkpoint = RunCheckpoint(tmp_path / 'last.pt', key='config A')
    assert checkpoint.resume(model, optimizer) is None       # nothing yet
    checkpoint.save(model, optimizer, step=7, history=[{'step': 7}])
    fresh, fresh_optimizer = torch.nn.Linear(3, 2), None
    fresh_optimizer = torch.optim.AdamW(fresh.parameters(), lr=1e-3)
    state = RunCheckpoint(tmp_path / 'last.pt', key='config A').resume(fresh, fresh_optimizer)
    assert state['step'] == 7 and state['history'] == [{'step': 7}]
    assert torch.equal(fresh.weight, model.weight)
    assert fresh_optimizer.state_dict()['state'][0]['step'] == optimizer.state_dict()['state'][0]['step']
    set_learning_rate(fresh_optimizer, 5e-4)
    assert fresh_optimizer.param_groups[0]['lr'] == 5e-4
    with pytest.raises(ConfigError, match='different training configuration'):
        RunCheckpoint(tmp_path / 'last.pt', key='config B').resume(fresh, fresh_optimizer)
