"""Post-training quantization: the physical input/output scaling, accuracy against the float
network inside the trained region, the accumulator bound, and the models it refuses."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from quantize_support import random_model, region_samples

from slipsense.model_export.estimator.card import load_model
from slipsense.model_export.fixedpoint.qref import INT32_MAX, infer
from slipsense.model_export.fixedpoint.quantize import (
    QuantizeError,
    Robot,
    features_to_raw,
    float_layers,
    quantize,
    quantize_loaded,
    raw_to_outputs,
)


def test_features_to_raw_by_hand():
    # t_flight 1.0 (non-dim) is sqrt(L/g) s; phi 1.9 rad is 19000 x 1e-4 rad; zeta 0.95 of
    # L = 0.5 m is 0.475 m = 4750 x 1e-4 m.
    X = np.array([[1.0, 0.5, 1.9, 0.95]])
    inputs = ["t_flight", "t_stance", "phi_td", "zeta_td"]
    raw = features_to_raw(X, inputs, Robot(leg_length=0.5, gravity=9.81))
    t_us = math.sqrt(0.5 / 9.81) * 1e6
    assert raw.tolist() == [[round(t_us), round(0.5 * t_us), 19000, 4750]]
    # Card order need not be the firmware order: columns are permuted into it.
    raw2 = features_to_raw(X[:, [2, 0, 3, 1]], ["phi_td", "t_flight", "zeta_td", "t_stance"],
                           Robot(leg_length=0.5, gravity=9.81))
    assert raw2.tolist() == raw.tolist()


def test_raw_outputs_to_physical_by_hand():
    # Xdot raw 1000 = 1 m/s = 1/sqrt(g L) non-dim; Y raw 13000 = 1.3 m = 1.3 / L.
    out = raw_to_outputs(np.array([[1000, 13000, 2000, 6500]]), Robot(leg_length=2.0, gravity=9.0))
    np.testing.assert_allclose(out, [[1 / math.sqrt(18.0), 0.65, 2 / math.sqrt(18.0), 0.325]])


@pytest.mark.parametrize("n_inputs,hidden", [(7, (32, 32)), (4, (16, 16, 16)), (7, (8,))])
def test_quantized_matches_float_inside_the_region(tmp_path, n_inputs, hidden):
    m = load_model(random_model(tmp_path, n_inputs, hidden, seed=n_inputs))
    robot = Robot()
    q = quantize_loaded(m, robot)
    X = region_samples(m.card, 20000, seed=1)
    out, status = infer(q, features_to_raw(X, m.inputs, robot))
    err = np.abs(raw_to_outputs(out, robot) - m.predict(X))
    # Xdot's raw unit (0.001 m/s) is 3.2e-4 non-dim, Y's 1e-4: the rounding of the output alone
    # gives MAEs of about a quarter of that; the network arithmetic must add little.
    assert err.mean(axis=0).max() < 1.5e-4, err.mean(axis=0)
    assert err.max() < 1e-3
    assert not status.any(), np.bincount(status)  # no saturation, nothing out of region


def test_output_raw_units_follow_leg_length_and_gravity(tmp_path):
    m = load_model(random_model(tmp_path, 4, (16,), seed=3))
    robot = Robot(leg_length=0.4, gravity=9.0)
    q = quantize_loaded(m, robot)
    X = region_samples(m.card, 2000, seed=2)
    raw = features_to_raw(X, m.inputs, robot)
    out, _ = infer(q, raw)
    # The float network on the same bus-resolution inputs (us, 1e-4 rad, 1e-4 m of L = 0.4 m)...
    t = math.sqrt(9.0 / 0.4) * 1e-6
    f = m.predict(raw * np.array([t, t, 1e-4, 1e-4 / 0.4]))
    # ...in CAN raw units: Xdot in 0.001 m/s of x' * sqrt(g L); Y in 0.0001 m of y * L.
    want = np.column_stack([f[:, 0] * math.sqrt(9.0 * 0.4) / 1e-3, f[:, 1] * 0.4 / 1e-4,
                            f[:, 2] * math.sqrt(9.0 * 0.4) / 1e-3, f[:, 3] * 0.4 / 1e-4])
    assert np.abs(out - want).max() < 1.0  # the output's own rounding is 0.5
    assert quantize_loaded(m, Robot()).model_id != q.model_id


def test_accumulator_bound_holds_when_it_limits_the_weights(tmp_path):
    # Equal-magnitude weights: 32768 * sum|W| binds long before int16 does.
    def edit(net):
        net[2].weight.copy_(torch.sign(net[2].weight) * 0.2)
        net[2].bias.fill_(3.0)

    m = load_model(random_model(tmp_path, 7, (32, 32), seed=5, edit=edit))
    q = quantize_loaded(m, Robot())
    layer = q.layers[1]
    bound = np.abs(layer.bias.astype(np.int64)) + 32768 * np.abs(
        layer.weights.astype(np.int64)).sum(axis=1)
    assert bound.max() <= INT32_MAX
    assert bound.max() > INT32_MAX * 0.99  # used, not wasted
    X = region_samples(m.card, 5000)
    err = np.abs(raw_to_outputs(infer(q, features_to_raw(X, m.inputs, Robot()))[0], Robot())
                 - m.predict(X))
    assert err.mean(axis=0).max() < 2e-4


def test_per_channel_scaling_runs_in_the_reference(tmp_path):
    m = load_model(random_model(tmp_path, 7, (32, 32), seed=6))
    q = quantize_loaded(m, Robot(), per_channel=True)
    assert all(layer.per_channel for layer in q.layers)
    X = region_samples(m.card, 5000)
    err = np.abs(raw_to_outputs(infer(q, features_to_raw(X, m.inputs, Robot()))[0], Robot())
                 - m.predict(X))
    assert err.mean(axis=0).max() < 1.5e-4


def test_refuses_layers_the_firmware_lacks():
    net = torch.nn.Sequential(torch.nn.Linear(4, 8), torch.nn.Tanh(), torch.nn.Linear(8, 4))
    with pytest.raises(QuantizeError, match="Tanh"):
        float_layers(net)
    net = torch.nn.Sequential(torch.nn.Linear(4, 8), torch.nn.ReLU(), torch.nn.Linear(8, 4),
                              torch.nn.ReLU())
    with pytest.raises(QuantizeError, match="ReLU"):
        float_layers(net)


def test_refuses_inputs_the_firmware_does_not_take(tmp_path):
    m = load_model(random_model(tmp_path, 4, (8,)))
    card = dict(m.card, inputs=["t_flight", "t_stance", "phi_td", "t_stance_prev"])
    with pytest.raises(QuantizeError, match="inputs"):
        quantize(card, float_layers(m.net), Robot())


def test_refuses_wrong_shapes(tmp_path):
    m = load_model(random_model(tmp_path, 7, (32, 32)))
    with pytest.raises(QuantizeError, match="layer 1"):
        quantize(dict(m.card, hidden=[32, 16]), float_layers(m.net), Robot())


@pytest.mark.parametrize("edit,match", [
    (lambda net: net[0].bias.fill_(1e12), "overflow"),        # bias swamps the weights
    (lambda net: net[2].weight.mul_(1e30), "too small|overflow"),  # scale out of range
    (lambda net: net[0].weight.fill_(float("nan")), "not finite"),
])
def test_refuses_weights_that_overflow_the_format(tmp_path, edit, match):
    m = load_model(random_model(tmp_path, 7, (16, 16), edit=edit))
    with pytest.raises(QuantizeError, match=match):
        quantize_loaded(m, Robot())


def test_robot_validation():
    with pytest.raises(QuantizeError, match="leg_length"):
        Robot(leg_length=0.0)
    with pytest.raises(QuantizeError, match="gravity"):
        Robot(gravity=float("nan"))
