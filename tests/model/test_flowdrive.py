"""Shapes of FlowDrive and the baselines; each ablation switch changes the graph as stated."""

from __future__ import annotations

import pytest
import torch

from flowdrive_pipeline.model import build_model
from flowdrive_pipeline.model.backbone import BasicBlock, ResNetBackbone
from flowdrive_pipeline.model.diffusion import start_noise
from flowdrive_pipeline.model.planner import LayerGate
from tests.model.fakes import FIELD_HW, fake_anchors, fake_batch, micro_config


@pytest.fixture(scope="module")
def batch() -> dict:
    return fake_batch(2)


def _model(**planner):
    torch.manual_seed(0)
    return build_model(micro_config(**planner), fake_anchors())


def test_flowdrive_shapes(batch: dict) -> None:
    model = _model()
    out = model(batch)
    assert out["bev_semantic_logits"].shape == (2, 7, 128, 256)
    assert out["agent_boxes"].shape == (2, 30, 5) and out["agent_logits"].shape == (2, 30)
    assert out["fields"].shape == (2, 2, *FIELD_HW)
    assert out["refined_anchors"].shape == (2, 20, 8, 2)
    assert len(out["layers"]) == 2
    for scores, poses in out["layers"]:
        assert scores.shape == (2, 20) and poses.shape == (2, 20, 8, 3)
    losses = model.compute_loss(out, batch)
    assert set(losses) == {
        "mode", "traj", "anchor", "anchor_offset", "flow", "seg", "det_cls", "det_box", "total"
    }  # fmt: skip
    parts = sum(float(v.detach()) for k, v in losses.items() if k != "total")
    assert abs(float(losses["total"].detach()) - parts) < 1e-3 * max(1.0, parts)
    pred = model.eval().predict(batch, start_noise(20, 0))
    assert pred["poses"].shape == (2, 20, 8, 3)
    assert ((pred["scores"] >= 0) & (pred["scores"] <= 1)).all()
    again = model.predict(batch)
    assert torch.equal(pred["poses"], again["poses"])  # default: the noise of seed 0
    other = model.predict(batch, start_noise(20, 1))
    assert not torch.equal(pred["poses"], other["poses"])


def test_no_flow_removes_module_params_and_loss(batch: dict) -> None:
    model = _model(flow=False)
    assert model.flow is None
    assert not any(name.startswith("flow.") for name, _ in model.named_parameters())
    losses = model.compute_loss(model(batch), {k: v for k, v in batch.items() if k[:2] != "u_"})
    assert "flow" not in losses and "anchor" in losses


def test_fixed_anchors_are_the_input_anchors(batch: dict) -> None:
    model = _model(adaptive_anchors=False)
    assert model.refiner is None
    out = model(batch)
    assert torch.equal(out["refined_anchors"], fake_anchors().expand(2, -1, -1, -1))
    assert "anchor" not in model.compute_loss(out, batch)


def test_adaptive_anchors_start_at_the_input_anchors_then_move(batch: dict) -> None:
    model = _model()
    out = model(batch)
    assert torch.allclose(out["refined_anchors"], fake_anchors().expand(2, -1, -1, -1))
    out["refined_anchors"].sum().backward()  # zero-initialised last layer still gets a gradient
    assert model.refiner.mlp[-1].weight.grad.abs().sum() > 0


def test_motion_decoupling_switch_controls_gates(batch: dict) -> None:
    gated = [n for n, _ in _model().named_parameters() if "gate" in n]
    assert len(gated) == 2 * 2  # mode + trajectory gate per decoder layer
    shared = _model(motion_decoupling=False)
    assert not [n for n, _ in shared.named_parameters() if "gate" in n]
    layer = shared.planner.layers[0]
    assert not hasattr(layer, "mode_gate")


def test_all_switches_off_is_diffusiondrive_shaped(batch: dict) -> None:
    model = _model(flow=False, adaptive_anchors=False, motion_decoupling=False)
    losses = model.compute_loss(model(batch), batch)
    assert set(losses) == {"mode", "traj", "seg", "det_cls", "det_box", "total"}


def test_layer_gate_weights_sum_to_one_and_select_when_peaked() -> None:
    gate = LayerGate(num_modes=5, num_inputs=3)
    torch.nn.init.normal_(gate.logits)
    assert torch.allclose(gate.weights().sum(-1), torch.ones(5))
    feats = [torch.full((2, 5, 4), float(i)) for i in range(3)]
    with torch.no_grad():
        gate.logits.zero_()
        gate.logits[:, 2] = 50.0  # peaked on the third input
    assert torch.allclose(gate(feats), feats[2], atol=1e-6)
    with torch.no_grad():
        gate.logits.zero_()  # uniform: the mean
    assert torch.allclose(gate(feats), torch.full((2, 5, 4), 1.0), atol=1e-6)


def test_baselines_single_mode(batch: dict) -> None:
    for kind in ("transfuser", "ego-mlp"):
        model = build_model(micro_config(kind=kind))
        out = model(batch)
        losses = model.compute_loss(out, batch)
        losses["total"].backward()
        assert all(p.grad is not None for p in model.parameters()), kind
        pred = model.predict(batch)
        assert pred["poses"].shape == (2, 1, 8, 3) and torch.equal(pred["scores"], torch.ones(2, 1))


def test_resnet34_layout_and_strides() -> None:
    net = ResNetBackbone(3, (64, 128, 256, 512), (3, 4, 6, 3))
    blocks = [m for m in net.modules() if isinstance(m, BasicBlock)]
    assert len(blocks) == 16  # ResNet-34
    x = net.stem(torch.zeros(1, 3, 64, 64))
    sizes = []
    for stage in net.stages:
        x = stage(x)
        sizes.append(x.shape[-1])
    assert sizes == [16, 8, 4, 2] and x.shape[1] == 512


def test_positive_by_prediction_picks_the_best_predicted_mode() -> None:
    model = _model(positive="prediction")
    poses = torch.zeros(1, 20, 8, 3)
    poses[0, 7, :, 0] = 5.0
    gt = torch.zeros(1, 8, 3)
    gt[0, :, 0] = 5.5
    out = {"layers": [(None, poses)], "refined_anchors": fake_anchors().unsqueeze(0)}
    assert model.positive(out, gt).tolist() == [7]


def test_kmeans_positive_ignores_the_refinement() -> None:
    """A refiner that moves mode 5 onto the GT does not change the kmeans positive (the fixed
    anchor nearest the GT) but does change the refined-anchor positive."""
    anchors = fake_anchors()  # (20, 8, 2)
    gt = torch.zeros(1, 8, 3)
    gt[0, :, :2] = anchors[2]  # the GT lies on K-Means anchor 2
    refined = anchors.unsqueeze(0).clone()
    refined[0, 2] += 3.0  # refinement pushes anchor 2 away ...
    refined[0, 5] = gt[0, :, :2]  # ... and mode 5 onto the GT
    out = {"layers": [], "refined_anchors": refined}
    assert _model(positive="kmeans").positive(out, gt).tolist() == [2]
    assert _model(positive="refined").positive(out, gt).tolist() == [5]


def test_conv_weights_and_sensor_inputs_are_channels_last(batch: dict) -> None:
    from flowdrive_pipeline.model.perception import prepare_inputs

    model = _model()
    convs = [m for m in model.modules() if isinstance(m, torch.nn.Conv2d)]
    assert convs and all(
        c.weight.is_contiguous(memory_format=torch.channels_last) for c in convs
    )
    cfg = model.cfg.perception
    camera, lidar = prepare_inputs(batch["camera"], batch["lidar_bev"], cfg)
    assert camera.is_contiguous(memory_format=torch.channels_last)
    assert lidar.is_contiguous(memory_format=torch.channels_last)
    # a checkpoint of a contiguous model loads into it, and the outputs are the same
    plain = _model().to(memory_format=torch.contiguous_format)
    model.load_state_dict(plain.state_dict())
    model.eval(), plain.eval()
    ours, theirs = model.predict(batch), plain.predict(batch)
    torch.testing.assert_close(ours["poses"], theirs["poses"], rtol=1e-4, atol=1e-4)


def test_driven_plan_and_jerk_losses_are_switches(batch: dict) -> None:
    from flowdrive_pipeline.errors import ConfigError

    cfg = micro_config(selection="blend")
    assert "driven" not in build_model(cfg, fake_anchors()).compute_loss(_model()(batch), batch)
    cfg.loss.driven = 48.0
    torch.manual_seed(0)
    model = build_model(cfg, fake_anchors())
    losses = model.compute_loss(model(batch), batch)
    assert float(losses["driven"].detach()) > 0
    cfg = micro_config()  # argmax drives one candidate: there is no blend to train
    cfg.loss.smooth = 24.0  # the jerk penalty needs no blend
    cfg.validate()
    torch.manual_seed(0)
    model = build_model(cfg, fake_anchors())
    losses = model.compute_loss(model(batch), batch)
    assert float(losses["smooth"].detach()) > 0 and "driven" not in losses
    cfg.loss.driven = 1.0
    with pytest.raises(ConfigError, match="selection = 'blend'"):
        cfg.validate()
