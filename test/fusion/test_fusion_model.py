"""The fusion network: closed gates shut X_L out, agent order means nothing, bad shapes are named."""

import pytest
import torch

from llm_nar_ros.fusion.model import FusionConfig, FusionNet

CFG = FusionConfig(theta_dim=6, nar_dim=16, d_model=32, heads=4, layers=3)


def _inputs(b=2, n=5, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(b, n, 6, generator=g), torch.randn(b, n, 16, generator=g)


def test_closed_gates_make_the_output_independent_of_x_l():
    torch.manual_seed(0)
    model = FusionNet(CFG).eval()
    assert all(a == 0.0 and f == 0.0 for a, f in model.gates())
    theta, x_l = _inputs()
    with torch.no_grad():
        a = model(theta, x_l)
        b = model(theta, x_l + 10 * torch.randn_like(x_l))
    assert torch.equal(a, b)


def test_open_gates_let_x_l_in_and_close_gates_shuts_it_again():
    torch.manual_seed(0)
    model = FusionNet(CFG).eval()
    with torch.no_grad():
        for layer in model.layers:
            layer.gate_attn.fill_(1.0)
        theta, x_l = _inputs()
        assert not torch.allclose(model(theta, x_l), model(theta, x_l + torch.randn_like(x_l)))
        model.close_gates()
        assert torch.equal(model(theta, x_l), model(theta, x_l + torch.randn_like(x_l)))


def test_permuting_agents_permutes_the_output():
    torch.manual_seed(1)
    model = FusionNet(CFG).eval()
    with torch.no_grad():
        for layer in model.layers:
            layer.gate_attn.fill_(0.7)
            layer.gate_ff.fill_(0.7)
        theta, x_l = _inputs(b=1, n=6)
        perm = torch.randperm(6)
        out = model(theta, x_l)
        out_p = model(theta[:, perm], x_l[:, perm])
    assert torch.allclose(out[:, perm], out_p, atol=1e-5)


def test_padding_agents_change_nothing():
    torch.manual_seed(2)
    model = FusionNet(CFG).eval()
    with torch.no_grad():
        for layer in model.layers:
            layer.gate_attn.fill_(1.0)
        theta, x_l = _inputs(b=1, n=4)
        mask = torch.tensor([[True, True, True, False]])      # agent 4 is padding
        a = model(theta, x_l, agent_mask=mask)
        t2, x2 = theta.clone(), x_l.clone()
        t2[0, 3] += 100.0
        x2[0, 3] += 100.0
        b = model(t2, x2, agent_mask=mask)
    assert torch.isfinite(a).all() and torch.allclose(a[0, :3], b[0, :3], atol=1e-5)


def test_cross_attention_reads_only_linked_agents():
    torch.manual_seed(3)
    model = FusionNet(FusionConfig(theta_dim=6, nar_dim=16, d_model=32, heads=4, layers=1)).eval()
    with torch.no_grad():
        model.layers[0].gate_attn.fill_(1.0)
        theta, x_l = _inputs(b=1, n=4)
        alone = torch.eye(4, dtype=torch.bool)[None]          # everyone reads only its own X_L
        c = model(theta, x_l, cross_mask=alone)
        x3 = x_l.clone()
        x3[0, 1] += 5.0
        d = model(theta, x3, cross_mask=alone)
    assert torch.allclose(c[0, [0, 2, 3]], d[0, [0, 2, 3]], atol=1e-6) and not torch.allclose(c[0, 1], d[0, 1])


def test_wrong_widths_are_named():
    model = FusionNet(CFG)
    with pytest.raises(ValueError, match="Theta is 7 wide"):
        model(torch.zeros(1, 3, 7), torch.zeros(1, 3, 16))
    with pytest.raises(ValueError, match="X_L has shape"):
        model(torch.zeros(1, 3, 6), torch.zeros(1, 4, 16))
