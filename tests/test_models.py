"""Tests of the forecasting models and their registry (tiny configurations; seconds on 2 cores)."""

from __future__ import annotations

import dataclasses
import io

import pytest
import torch

from forecast import models
from forecast.models import ForecastModel
from forecast.models.hmr import HMR

DIM = 6
OBSERVED = 8
# One tiny configuration per registered model; test_every_model_has_a_tiny_config keeps it complete.
TINY: dict[str, dict] = {
    "hmr": {"hidden": 8, "steps": 2},
    "res_gru": {"hidden": 16},
    "erd": {"encoder": 8, "hidden": 12, "decoder": 8, "decoder_bottleneck": 6},
    "lstm3lr": {"hidden": 12},
    "xyz": {"hidden": 12},
    "dct_mlp": {"in_frames": OBSERVED, "out_frames": 3, "blocks": 2},
    "zero_velocity": {},
}
TRAINABLE = [name for name in TINY if name != "zero_velocity"]
# Slightly wider than TINY so that memorising a batch takes ~50-150 steps, well inside the budget.
OVERFIT: dict[str, dict] = {
    **TINY,
    "hmr": {"hidden": 16, "steps": 2},
    "erd": {"encoder": 16, "hidden": 24, "decoder": 16, "decoder_bottleneck": 16},
    "lstm3lr": {"hidden": 24},
    "xyz": {"hidden": 24},
}


def tiny(name: str, seed: int = 0, dtype: torch.dtype = torch.float32) -> ForecastModel:
    torch.manual_seed(seed)
    return models.build(name, DIM, **TINY[name]).to(dtype)


def batch(size: int = 3, frames: int = OBSERVED, seed: int = 1, dtype=torch.float32):
    generator = torch.Generator().manual_seed(seed)
    return torch.randn(size, frames, DIM, generator=generator, dtype=dtype)


def test_every_model_has_a_tiny_config():
    assert set(TINY) == set(models.available())


# --- every registered model -------------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(TINY))
@pytest.mark.parametrize("horizon", [1, 3, 10, 25])
def test_output_shape_any_horizon(name, horizon):
    model = tiny(name)
    observed = batch()
    out = model(observed, horizon)
    assert out.shape == (3, horizon, DIM)
    assert torch.isfinite(out).all()
    with torch.inference_mode():
        assert model(observed, horizon).shape == (3, horizon, DIM)


@pytest.mark.parametrize("name", sorted(TINY))
def test_attributes(name):
    model = tiny(name)
    assert model.name == name
    assert model.dim == DIM
    assert dataclasses.is_dataclass(model.config)
    assert isinstance(model.config, models.config_class(name))
    assert model.space == ("positions" if name == "xyz" else "lie")
    assert model.trainable == (name != "zero_velocity")


@pytest.mark.parametrize("name", TRAINABLE)
def test_gradients_reach_every_parameter(name):
    model = tiny(name)
    loss = model(batch(), 5).pow(2).mean()
    loss.backward()
    for pname, param in model.named_parameters():
        assert param.grad is not None, pname
        assert torch.isfinite(param.grad).all(), pname
        assert param.grad.abs().sum() > 0, pname


@pytest.mark.parametrize("name", TRAINABLE)
def test_tiny_model_overfits_one_batch(name):
    torch.manual_seed(0)
    model = models.build(name, DIM, **OVERFIT[name])
    observed = batch(size=4)
    target = torch.randn(4, 3, DIM, generator=torch.Generator().manual_seed(7))
    optimiser = torch.optim.Adam(model.parameters(), lr=1e-2)
    first = None
    for _ in range(400):
        optimiser.zero_grad()
        loss = torch.nn.functional.mse_loss(model(observed, 3), target)
        loss.backward()
        optimiser.step()
        first = first if first is not None else loss.item()
        if loss.item() < first / 10:
            break
    assert loss.item() < first / 10, (first, loss.item())


def test_zero_velocity_repeats_last_frame():
    model = tiny("zero_velocity")
    observed = batch()
    out = model(observed, 4)
    assert torch.equal(out, observed[:, -1:].expand(-1, 4, -1))
    assert list(model.parameters()) == []
    assert model.count_parameters() == 0


@pytest.mark.parametrize("name", sorted(TINY))
def test_state_dict_round_trip(name):
    source, other = tiny(name, seed=0), tiny(name, seed=1)
    buffer = io.BytesIO()
    torch.save(source.state_dict(), buffer)
    buffer.seek(0)
    other.load_state_dict(torch.load(buffer, weights_only=True))
    observed = batch()
    with torch.inference_mode():
        assert torch.equal(source(observed, 12), other(observed, 12))


@pytest.mark.parametrize("name", sorted(TINY))
def test_deterministic_given_seed(name):
    observed = batch()
    first = tiny(name, seed=3)(observed, 6)
    second = tiny(name, seed=3)(observed, 6)
    assert torch.equal(first, second)
    if name in TRAINABLE:
        assert not torch.equal(first, tiny(name, seed=4)(observed, 6))


@pytest.mark.parametrize("name", sorted(TINY))
def test_bad_inputs_raise(name):
    model = tiny(name)
    with pytest.raises(ValueError):
        model(torch.zeros(2, OBSERVED, DIM + 1), 3)
    with pytest.raises(ValueError):
        model(torch.zeros(OBSERVED, DIM), 3)
    with pytest.raises(ValueError):
        model(batch(), 0)
    with pytest.raises(ValueError):
        model(torch.zeros(2, model.min_observed - 1, DIM), 3)
    assert model(torch.zeros(2, model.min_observed, DIM), 2).shape == (2, 2, DIM)


def test_dct_mlp_uses_last_in_frames_and_slides():
    model = tiny("dct_mlp")
    observed = batch(frames=OBSERVED + 5)
    out = model(observed, 7)
    assert torch.equal(out, model(observed[:, -OBSERVED:], 7))
    # Frames 4..6 come from a second pass over the window ending with the first pass's output.
    first = model.predict_chunk(observed[:, -OBSERVED:])
    window = torch.cat([observed, first], dim=1)[:, -OBSERVED:]
    assert torch.allclose(out[:, :3], first)
    assert torch.allclose(out[:, 3:6], model.predict_chunk(window))


def test_dct_matrix_is_orthonormal():
    model = tiny("dct_mlp")
    eye = torch.eye(OBSERVED)
    assert torch.allclose(model.dct @ model.idct, eye, atol=1e-6)
    assert torch.allclose(model.idct, model.dct.t())


# --- parameter counts at the paper's sizes ---------------------------------------------------


def test_paper_parameter_counts():
    hmr = models.build("hmr", 54, hidden=300, steps=10, window=3)
    assert hmr.count_parameters() == 4_422_654
    assert hmr.count_parameters(tf_biases=False) == 4_422_654 + 2 * 1200
    res_gru = models.build("res_gru", 54)
    assert res_gru.count_parameters() == 6_684_726
    assert res_gru.count_parameters(tf_biases=False) == 6_684_726 + 2 * 3072
    assert 0.1e6 < models.build("dct_mlp", 54).count_parameters() < 0.15e6
    assert models.build("hmr", 54, window=1).count_parameters() < hmr.count_parameters()


# --- HMR against a plainly written reference ---------------------------------------------------


def _lstm_cell(cell: torch.nn.LSTMCell, x, h, c):
    gates = cell.weight_ih @ x + cell.bias_ih + cell.weight_hh @ h + cell.bias_hh
    i, f, g, o = gates.chunk(4)
    c = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
    return torch.sigmoid(o) * torch.tanh(c), c


def reference_hmr(model: HMR, observed: torch.Tensor, horizon: int):
    """docs/design.md section 4 with a Python loop over sequences, frames and named gates."""
    cfg = model.config
    size, k = cfg.hidden, cfg.window // 2
    offsets = list(range(-k, k + 1))
    names = ["o", "q", "i"] + [f"n{m}" for m in offsets]  # n0 is the forget gate f

    def block(tensor, name, names=names):
        index = names.index(name)
        return tensor[index * size : (index + 1) * size]

    u, w, b, z = (
        model.frame_u.weight,
        model.frame_w.weight,
        model.frame_w.bias,
        model.frame_z.weight,
    )
    sw, sb = model.seq_w.weight, model.seq_w.bias
    seq = ["g", "f", "o"]
    zm, zf = model.seq_z_mean.weight, model.seq_z_frame.weight

    def gate(values):
        stacked = torch.stack(values)
        return torch.softmax(stacked, 0) if cfg.normalise_gates else torch.sigmoid(stacked)

    states, predictions = [], []
    for p in observed:
        frames = p.shape[0] - 1
        x = [model.embed.weight @ p[j] + model.embed.bias for j in range(frames)]
        h, c = list(x), list(x)
        g = sum(h) / frames
        cg = g.clone()
        zero = torch.zeros(size, dtype=p.dtype)
        for _ in range(cfg.steps):

            def at(states, j, frames=frames, zero=zero):
                return states[j] if 0 <= j < frames else zero

            new_h, new_c = [], []
            for j in range(frames):
                context = torch.cat([at(h, j + m) for m in offsets])
                pre = {
                    n: block(u, n) @ context + block(w, n) @ x[j] + block(z, n) @ g + block(b, n)
                    for n in names
                }
                competing = names[1:]
                weights = dict(zip(competing, gate([pre[n] for n in competing]), strict=True))
                cj = weights["q"] * cg + weights["i"] * x[j]
                for m in offsets:
                    cj = cj + weights[f"n{m}"] * at(c, j + m)
                new_c.append(cj)
                new_h.append(torch.sigmoid(pre["o"]) * torch.tanh(cj))
            hbar = sum(h) / frames
            fg = block(sw, "g", seq) @ g + zm[:size] @ hbar + block(sb, "g", seq)
            fj = [block(sw, "f", seq) @ g + zf @ h[j] + block(sb, "f", seq) for j in range(frames)]
            og = torch.sigmoid(block(sw, "o", seq) @ g + zm[size:] @ hbar + block(sb, "o", seq))
            weights = gate([fg] + fj)
            cg_new = weights[0] * cg + sum(weights[1 + j] * c[j] for j in range(frames))
            g = og * torch.tanh(cg_new)
            cg, h, c = cg_new, new_h, new_c
        states.append((torch.stack(h), torch.stack(c), g, cg))

        c_bar = sum(c) / frames
        h1, c1 = sum(h) / frames, c_bar
        h2, c2 = (sum(h) + g) / (frames + 1), c_bar
        frame, out = p[-1], []
        for _ in range(horizon):
            h1, c1 = _lstm_cell(model.dec1, frame, h1, c1)
            h2, c2 = _lstm_cell(model.dec2, h1, h2, c2)
            frame = model.out.weight @ h2 + model.out.bias + frame
            out.append(frame)
        predictions.append(torch.stack(out))
    stacked = [torch.stack([s[i] for s in states]) for i in range(4)]
    return stacked, torch.stack(predictions)


@pytest.mark.parametrize("window", [1, 3, 5])
@pytest.mark.parametrize("normalise", [True, False])
def test_hmr_vectorised_matches_per_frame_reference(window, normalise):
    torch.manual_seed(0)
    model = models.build(
        "hmr", DIM, hidden=5, steps=3, window=window, normalise_gates=normalise
    ).double()
    observed = batch(size=2, frames=7, dtype=torch.float64)
    with torch.no_grad():
        (h, c, g, cg), expected = reference_hmr(model, observed, horizon=4)
        for got, want in zip(model.encode(observed[:, :-1]), (h, c, g, cg), strict=True):
            torch.testing.assert_close(got, want, rtol=1e-10, atol=1e-12)
        torch.testing.assert_close(model(observed, 4), expected, rtol=1e-10, atol=1e-12)


def test_hmr_gate_normalisation_changes_the_model():
    observed = batch()
    normalised = models.build("hmr", DIM, hidden=8, steps=2, normalise_gates=True)
    plain = models.build("hmr", DIM, hidden=8, steps=2, normalise_gates="false")
    assert plain.config.normalise_gates is False
    plain.load_state_dict(normalised.state_dict())
    with torch.no_grad():
        assert not torch.allclose(normalised(observed, 3), plain(observed, 3))


def test_hmr_normalised_sequence_cell_is_a_convex_combination():
    # With softmax gates c_g' is a convex combination of c_g and the frame cells, so it cannot
    # grow with the number of frames; with sigmoids it can.
    torch.manual_seed(0)
    model = models.build("hmr", DIM, hidden=8, steps=1)
    observed = batch(frames=40)
    with torch.no_grad():
        x = model.embed(observed[:, :-1])
        _, _, _, cg = model.encode(observed[:, :-1])
    bound = torch.maximum(x.abs().amax(dim=1), x.mean(dim=1).abs())
    assert (cg.abs() <= bound + 1e-6).all()


def test_hmr_config_validation():
    for bad in ({"window": 2}, {"window": 0}, {"steps": 0}, {"hidden": 0}):
        with pytest.raises(ValueError):
            models.build("hmr", DIM, **bad)


# --- registry --------------------------------------------------------------------------------


def test_registry_lists_models():
    assert models.available() == sorted(models.MODELS)
    assert {"hmr", "res_gru", "erd", "lstm3lr", "xyz", "dct_mlp", "zero_velocity"} <= set(
        models.available()
    )


def test_unknown_model_lists_known_ones():
    with pytest.raises(ValueError, match="res_gru") as info:
        models.build("nope", DIM)
    assert "nope" in str(info.value)
    with pytest.raises(ValueError, match="hmr"):
        models.config_class("nope")


def test_unknown_key_names_key_and_valid_keys():
    with pytest.raises(ValueError) as info:
        models.build("hmr", DIM, hiden=3)
    message = str(info.value)
    assert "hiden" in message
    for key in ("hidden", "steps", "window", "normalise_gates"):
        assert key in message


def test_string_overrides_are_coerced():
    model = models.build("hmr", DIM, hidden="7", steps="2", window="1", normalise_gates="no")
    assert model.config == models.config_class("hmr")(
        hidden=7, steps=2, window=1, normalise_gates=False
    )
    assert models.build("erd", DIM, residual="True", hidden=4.0).config.residual is True


@pytest.mark.parametrize(
    "key, value", [("hidden", "abc"), ("hidden", "2.5"), ("hidden", True), ("normalise_gates", "x")]
)
def test_bad_override_values(key, value):
    with pytest.raises(ValueError, match=key):
        models.build("hmr", DIM, **{key: value})


def test_register_rejects_duplicates_and_bad_classes():
    with pytest.raises(ValueError, match="already registered"):
        models.register("hmr")(
            type("Other", (ForecastModel,), {"Config": models.MODELS["hmr"].Config})
        )
    with pytest.raises(TypeError):
        models.register("no_config_model")(type("NoConfig", (ForecastModel,), {}))
    assert "no_config_model" not in models.MODELS


def test_register_adds_a_model():
    @dataclasses.dataclass(frozen=True)
    class Config:
        scale: float = 1.0

    class Scaled(ForecastModel):
        def __init__(self, dim, config):
            super().__init__(dim, config)

        def forward(self, observed, horizon):
            return self.config.scale * observed[:, -1:].expand(-1, horizon, -1)

    Scaled.Config = Config
    try:
        models.register("scaled_test")(Scaled)
        assert "scaled_test" in models.available()
        model = models.build("scaled_test", DIM, scale="2")
        assert model.config.scale == 2.0 and model.name == "scaled_test"
    finally:
        models.MODELS.pop("scaled_test", None)
