"""The switch-noise network (estimator.switch_noise): its residual of two consecutive windows is
moved by a switch's jitter and not by ground steps, so the two-window check's learned limit,
taught by it, falls to the floor on a clean switch even where every touchdown steps; the card
entry is checked and holds what its command measures."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from slipsense.hil_sim.slip.model import SlipParams
from slipsense.model_export.estimator import switch_noise as sn
from slipsense.model_export.estimator.card import ModelError, check_card, load_model
from slipsense.model_export.estimator.features import HISTORY_INPUTS
from slipsense.model_export.estimator.innovation import switch_of, window_pairs
from slipsense.model_export.report import status


@pytest.fixture(scope="module")
def model():
    m = load_model("default")
    assert m.switch_noise is not None, "the committed default has no switch-noise network"
    return m


def _pairs(m, step: float, switch=None, runners: int = 40, seed: int = 77):
    return window_pairs(SlipParams(**m.card["params"]), m.card["ranges"], m.inputs, runners,
                        seed, step, switch)


def test_pair_inputs_are_window_i_then_what_window_i_1_adds():
    rng = np.random.default_rng(1)
    prev, cur = rng.random((5, 7)), rng.random((5, 7))
    P = sn.pair_inputs(prev, cur, HISTORY_INPUTS)
    assert P.shape == (5, 11)
    assert np.array_equal(P[:, :7], cur)
    col = {n: k for k, n in enumerate(HISTORY_INPUTS)}
    assert np.array_equal(P[:, 7:], prev[:, [col["t_flight"], col["t_stance_prev"],
                                             col["phi_td_prev"], col["zeta_td_prev"]]])
    # another column order of the windows gives the same pairs
    order = list(reversed(HISTORY_INPUTS))
    perm = [HISTORY_INPUTS.index(n) for n in order]
    assert np.array_equal(sn.pair_inputs(prev[:, perm], cur[:, perm], order), P)


def test_ground_steps_do_not_move_the_residual_and_jitter_does(model):
    """Mean |residual| over stepped ground (0.05 L at every touchdown) within 30% of flat ground
    through an ideal switch, and at least 2.5 times higher through the typical switch's jitter
    with or without steps."""
    def mean_abs(step, switch=None):
        p = _pairs(model, step, switch)
        r = np.abs(model.pair_noise(p.prev, p.cur))
        return float(np.nanmean(r))

    jitter = switch_of(model.card, "jitter", 5)
    flat, stepped = mean_abs(0.0), mean_abs(0.05)
    assert stepped < 1.3 * flat
    assert mean_abs(0.0, jitter) > 2.5 * flat and mean_abs(0.05, jitter) > 2.5 * stepped


def test_steps_at_every_touchdown_no_longer_hold_the_limit_at_the_cards(model):
    """40-stride runs stepping 0.05 L at every touchdown through an ideal switch: the product
    status (learned limit taught by the switch-noise network) flags most stepped strides once
    it has learned; the same rule taught by |d| itself, as without the network, few."""
    ctx = status_context(model)
    pairs = status.terrain_windows(ctx, model, 15, 5, status.STEP, None, 40)
    late = pairs.stride >= status.SETTLED_FROM
    with_noise = status.pair_flags(model, pairs)[late].mean()
    plain = _without_noise(model)
    without = status.pair_flags(plain, pairs)[late].mean()
    assert with_noise > 0.85 and without < 0.4, (with_noise, without)


def status_context(model):
    from types import SimpleNamespace

    return SimpleNamespace(params=SlipParams(**model.card["params"]),
                           state_range=model.card["ranges"]["state"])


def _without_noise(model):
    card = dict(model.card)
    card.pop("switch_noise")
    return replace(model, card=card, switch_noise=None)


@pytest.mark.parametrize("change, match", [
    (lambda c: c["switch_noise"].update(scale=0.0), "scale must be"),
    (lambda c: c["switch_noise"].update(scale="5"), "scale must be"),
    (lambda c: c["switch_noise"].update(inputs=list(HISTORY_INPUTS)), "inputs must be"),
    (lambda c: c["switch_noise"].pop("scale"), "missing key"),
    (lambda c: c["innovation"].pop("floor"), "needs an 'innovation' entry with a floor"),
    (lambda c: c.pop("innovation"), "needs an 'innovation' entry with a floor"),
])
def test_a_malformed_switch_noise_entry_is_refused(model, change, match):
    card = json.loads(json.dumps(model.card))
    check_card(card, model.card_path)  # the committed card is accepted
    change(card)
    with pytest.raises(ModelError, match=match):
        check_card(card, model.card_path)


def test_the_card_holds_the_scale_its_command_measures(model):
    assert model.card["switch_noise"]["scale"] == pytest.approx(sn.measure_scale(model),
                                                                abs=1e-6)


def test_the_command_trains_attaches_and_the_export_runs_it(tmp_path, capsys):
    """`switch_noise --model CARD` on a copy of the default's card without the network: the
    card gains the entry and its weights, loads, its rule learns from the network, and the
    export writes the network into the C; a card without a learned limit is refused."""
    import shutil

    from slipsense.model_export.fixedpoint.exporter import export_model

    src = load_model("default").card_path.parent
    for f in ("default.json", "default.npz", "default_check.npz", "default_selfcal.npz"):
        shutil.copy(src / f, tmp_path / f)
    card = json.loads((tmp_path / "default.json").read_text())
    card.pop("switch_noise")
    (tmp_path / "default.json").write_text(json.dumps(card))
    assert sn.main(["--model", str(tmp_path / "default.json"), "--runners", "20",
                    "--max-seconds", "2", "--epochs", "5", "--quiet"]) == 0
    m = load_model(tmp_path / "default.json")
    assert m.switch_noise is not None and (tmp_path / "default_noise.npz").is_file()
    assert m.innovation_rule.noise_scale == m.card["switch_noise"]["scale"] > 0
    out = export_model(m, tmp_path / "c", name="mine")
    text = next(p for p in out if p.suffix == ".c").read_text()
    assert "ss_model_mine_noise" in text and ".noise_scale_q16 = " in text
    card.pop("innovation")
    (tmp_path / "default.json").write_text(json.dumps(card))
    assert sn.main(["--model", str(tmp_path / "default.json"), "--quiet"]) == 2
    assert "no learned two-window limit to teach" in capsys.readouterr().out
    for bad, message in ((["--hidden", "96,x"], "comma-separated layer widths"),
                         (["--runners", "3"], "--runners must be at least 10")):
        with pytest.raises(SystemExit) as exc:
            sn.main(["--model", str(tmp_path / "default.json"), *bad])
        assert exc.value.code == 2 and message in capsys.readouterr().err
