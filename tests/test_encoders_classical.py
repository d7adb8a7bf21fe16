"""Tests for the classical encoders, the classical Q-networks and frame preprocessing."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from qrl.models.classical import NETWORKS, make_classical, param_count
from qrl.models.encoders import (
    ConvEncoder,
    DenseEncoder,
    conv_out_size,
    make_encoder,
    min_frame_side,
    uncovered_rows,
)
from qrl.models.preprocess import is_small_frame, scale_frames

ATARI = (84, 84, 4)
MINATAR = (10, 10, 4)
VECTOR = (4,)
PAPER_N = (72, 162, 252)  # 3 (6n - 6) for n = 5, 10, 15
RELEASED_N = (48, 108, 168)  # 2 (6n - 6)


def dense_p(n_in: int, n_out: int) -> int:
    """Hand count of a Dense layer: kernel plus bias."""
    return n_in * n_out + n_out


def conv_p(k: int, c_in: int, c_out: int) -> int:
    """Hand count of a k x k Conv layer: kernel plus bias."""
    return k * k * c_in * c_out + c_out


def sample_obs(shape: tuple[int, ...], batch: int = 3, seed: int = 0) -> np.ndarray:
    """Random uint8 frames for frame shapes, random float32 vectors otherwise."""
    rng = np.random.default_rng(seed)
    if len(shape) == 3 and not is_small_frame(shape):
        return rng.integers(0, 256, size=(batch, *shape), dtype=np.uint8)
    return rng.uniform(-1.0, 1.0, size=(batch, *shape)).astype(np.float32)


def n_params(module, shape: tuple[int, ...]) -> int:
    """Parameter count of module on obs_shape, from shapes only (no compute)."""
    obs = jnp.zeros((1, *shape), jnp.uint8 if len(shape) == 3 else jnp.float32)
    return param_count(jax.eval_shape(module.init, jax.random.key(0), obs))


ENCODER_CASES = [
    (kind, arch, shape)
    for shape in (ATARI, MINATAR)
    for kind in ("dense", "conv")
    for arch in ("paper", "released")
] + [("vector", "paper", VECTOR), ("vector", "released", VECTOR)]


def test_scale_frames_uint8_bool_float():
    frames = np.arange(256, dtype=np.uint8).reshape(4, 8, 8)
    scaled = scale_frames(frames)
    assert scaled.dtype == jnp.float32
    np.testing.assert_allclose(np.asarray(scaled), frames.astype(np.float64) / 255.0, rtol=1e-6)
    assert float(scaled.max()) == 1.0 and float(scaled.min()) == 0.0
    floats = np.linspace(-3.0, 7.0, 12, dtype=np.float32)
    np.testing.assert_array_equal(np.asarray(scale_frames(floats)), floats)
    np.testing.assert_array_equal(np.asarray(scale_frames(np.array([True, False]))), [1.0, 0.0])
    with pytest.raises(ValueError, match="uint8"):
        scale_frames(np.ones((2, 2), np.int32))


def case_id(case: tuple) -> str:
    """Readable test id, e.g. 'conv-paper-84x84x4'."""
    kind, arch, shape = case
    return f"{kind}-{arch}-{'x'.join(map(str, shape))}"


# the released 84x84 encoders out of make test (CI time): the paper's and both at 10x10 stay
SLOW_CASES = [pytest.param(*c, marks=pytest.mark.slow) if c[1] == "released" and c[2] == ATARI
              else c for c in ENCODER_CASES]


@pytest.mark.parametrize(("kind", "arch", "shape"), SLOW_CASES, ids=map(case_id, ENCODER_CASES))
def test_encoder_outputs_and_gradients(kind, arch, shape):
    n = 72 if arch == "paper" else 48
    model = make_encoder(kind, arch, shape, n)
    obs = sample_obs(shape, seed=7)
    params = model.init(jax.random.key(1), obs)
    target = jnp.asarray(np.random.default_rng(8).normal(size=(3, n)), jnp.float32)

    def loss(p):
        out = model.apply(p, obs)
        return jnp.mean((out - target) ** 2), out

    (_, out), grads = jax.jit(jax.value_and_grad(loss, has_aux=True))(params)
    assert out.shape == (3, n) and out.dtype == jnp.float32
    assert bool(jnp.all(jnp.isfinite(out)))
    assert float(jnp.max(jnp.abs(out[0] - out[1]))) > 0.0  # different inputs, different angles
    for path, g in jax.tree_util.tree_leaves_with_path(grads):
        assert bool(jnp.all(jnp.isfinite(g))), path
        assert float(jnp.max(jnp.abs(g))) > 0.0, path


@pytest.mark.parametrize(
    ("kind", "arch"),
    [("dense", "paper"), ("dense", "released"), ("conv", "paper"), ("conv", "released")],
)
def test_pixel_encoders_scale_uint8(kind, arch):
    model = make_encoder(kind, arch, ATARI, 48)
    obs = sample_obs(ATARI, batch=2, seed=3)
    params = model.init(jax.random.key(2), obs)
    full_u8 = np.full((1, *ATARI), 255, np.uint8)
    full_f = np.ones((1, *ATARI), np.float32)
    np.testing.assert_allclose(
        model.apply(params, full_u8), model.apply(params, full_f), rtol=1e-5, atol=1e-6
    )
    np.testing.assert_allclose(
        model.apply(params, obs),
        model.apply(params, obs.astype(np.float32) / 255.0),
        rtol=1e-4,
        atol=1e-5,
    )
    # an unscaled float frame (0..255) must give a different answer, so scaling really happens
    assert not np.allclose(model.apply(params, full_u8), model.apply(params, full_f * 255.0))


@pytest.mark.parametrize("name", ["classical", "nature", "classical-small"])
def test_classical_atari_shape_and_scaling(name):
    model = make_classical(name, ATARI, 6)
    obs = sample_obs(ATARI, seed=4)
    params = model.init(jax.random.key(0), obs)
    q = model.apply(params, obs)
    assert q.shape == (3, 6) and bool(jnp.all(jnp.isfinite(q)))
    assert float(jnp.max(jnp.abs(q[0] - q[2]))) > 0.0
    np.testing.assert_allclose(
        q, model.apply(params, obs.astype(np.float32) / 255.0), rtol=1e-4, atol=1e-5
    )


@pytest.mark.parametrize(
    ("name", "shape"), [("minatar", MINATAR), ("classical-small", MINATAR), ("mlp", VECTOR)]
)
def test_classical_small_observations(name, shape):
    model = make_classical(name, shape, 4)
    obs = sample_obs(shape, seed=5)
    q = model.apply(model.init(jax.random.key(0), obs), obs)
    assert q.shape == (3, 4) and bool(jnp.all(jnp.isfinite(q)))
    assert float(jnp.max(jnp.abs(q[0] - q[1]))) > 0.0


def test_released_counts_match_hand_computation():
    flat = 84 * 84 * 4
    trunk = dense_p(flat, 3) + dense_p(3, 50)
    # VALID sizes by hand: 84 -(8, s6)-> 13 -(4, s4)-> 3 -(3, s2)-> 1, so 64 features
    convs = conv_p(8, 4, 32) + conv_p(4, 32, 64) + conv_p(3, 64, 64)
    for u in RELEASED_N:
        dense = n_params(make_encoder("dense", "released", ATARI, u), ATARI)
        conv = n_params(make_encoder("conv", "released", ATARI, u), ATARI)
        assert dense == trunk + dense_p(50, u) and conv == convs + dense_p(64, u)
    assert n_params(make_encoder("dense", "released", ATARI, 48), ATARI) == 87_323
    assert n_params(make_encoder("conv", "released", ATARI, 48), ATARI) == 81_104


def test_released_conv_feature_map_sizes():
    model = make_encoder("conv", "released", ATARI, 48)
    obs = sample_obs(ATARI, batch=1)
    _, state = model.apply(model.init(jax.random.key(0), obs), obs, capture_intermediates=True)
    inter = state["intermediates"]
    shapes = [inter[f"Conv_{i}"]["__call__"][0].shape for i in range(3)]
    assert shapes == [(1, 13, 13, 32), (1, 3, 3, 64), (1, 1, 1, 64)]


def test_paper_counts_match_hand_computation_and_order():
    pooled = 21 * 21 * 4  # AvgPool 4x4 of 84x84x4
    # VALID sizes: 84 -(8, s4)-> 20 -(4, s2)-> 9 -(3, s2)-> 4, so 4*4*16 = 256 features
    convs = conv_p(8, 4, 8) + conv_p(4, 8, 16) + conv_p(3, 16, 16) + dense_p(256, 32)
    for u in PAPER_N:
        dense = n_params(make_encoder("dense", "paper", ATARI, u), ATARI)
        conv = n_params(make_encoder("conv", "paper", ATARI, u), ATARI)
        assert dense == dense_p(pooled, 8) + dense_p(8, u)
        assert conv == convs + dense_p(32, u)
        assert 10**4 <= dense < 10**5 and 10**4 <= conv < 10**5


@pytest.mark.parametrize("shape", [MINATAR, VECTOR])
def test_paper_encoders_on_small_inputs_are_order_1e3_to_1e5(shape):
    kinds = ("vector",) if shape == VECTOR else ("dense", "conv")
    for kind in kinds:
        for u in PAPER_N:
            assert 10**3 <= n_params(make_encoder(kind, "paper", shape, u), shape) < 10**5


def test_classical_counts():
    def classical_hand(a: int) -> int:
        # 84 -> 20 -> 9 -> 7 -> 5: 5*5*128 = 3200 features
        convs = conv_p(8, 4, 32) + conv_p(4, 32, 64) + conv_p(3, 64, 128) + conv_p(3, 128, 128)
        return convs + dense_p(3200, 1024) + dense_p(1024, 512) + dense_p(512, a)

    for a in (4, 6):
        big = n_params(make_classical("classical", ATARI, a), ATARI)
        nature = n_params(make_classical("nature", ATARI, a), ATARI)
        small = n_params(make_classical("classical-small", ATARI, a), ATARI)
        assert big == classical_hand(a) and 10**5 <= big < 10**7
        assert 10**5 <= nature < 10**7 and 10**3 <= small < 10**5
        assert small == dense_p(21 * 21 * 4, 8) + dense_p(8, 32) + dense_p(32, a)
    # the Nature DQN count (7x7x64 = 3136 features into Dense(512)) for 4 actions
    assert n_params(make_classical("nature", ATARI, 4), ATARI) == 1_686_180


def test_head_is_linear():
    model = make_encoder("vector", "paper", VECTOR, 8)
    obs = sample_obs(VECTOR)
    params = model.init(jax.random.key(0), obs)
    head = max(params["params"], key=lambda name: int(name.split("_")[-1]))
    scaled = jax.tree_util.tree_map(lambda x: x, params)
    scaled["params"][head] = jax.tree_util.tree_map(lambda x: 10.0 * x, params["params"][head])
    np.testing.assert_allclose(
        model.apply(scaled, obs), 10.0 * model.apply(params, obs), rtol=1e-5, atol=1e-6
    )


def test_leading_batch_dims_and_seed_vmap():
    model = make_encoder("dense", "paper", MINATAR, 16)
    obs = sample_obs(MINATAR, batch=6).reshape(2, 3, *MINATAR)
    params = model.init(jax.random.key(0), obs[0])
    out = model.apply(params, obs)
    assert out.shape == (2, 3, 16)
    np.testing.assert_allclose(out[1], model.apply(params, obs[1]), rtol=1e-5, atol=1e-6)
    keys = jax.random.split(jax.random.key(1), 2)
    seeds = jax.vmap(lambda k: model.init(k, obs[0]))(keys)
    kernel = seeds["params"]["Dense_0"]["kernel"]
    assert kernel.shape == (2, 400, 16) and not np.allclose(kernel[0], kernel[1])


def test_conv_geometry_helpers():
    sizes = [conv_out_size(s, k, st) for s, k, st in [(84, 8, 6), (13, 4, 4), (3, 3, 2)]]
    assert sizes == [13, 3, 1]
    assert conv_out_size(5, 8, 4) == 0
    assert min_frame_side(((32, 8, 4), (64, 4, 2), (64, 3, 1))) == 36
    assert min_frame_side(((32, 8, 6), (64, 4, 4), (64, 3, 2))) == 74


def test_describe_lists_layers():
    assert make_encoder("dense", "released", ATARI, 48).describe() == (
        "Flatten, Dense(3, relu), Dense(50, relu), Dense(48)"
    )
    assert make_encoder("dense", "paper", ATARI, 72).describe() == (
        "AvgPool(4x4, stride 4), Flatten, Dense(8, relu), Dense(72)"
    )
    assert make_classical("nature", ATARI, 6).describe() == (
        "Conv(32, 8x8, stride 4), Conv(64, 4x4, stride 2), Conv(64, 3x3, stride 1), Flatten, "
        "Dense(512, relu), Dense(6)"
    )


def test_unknown_names_and_bad_shapes_raise():
    with pytest.raises(ValueError, match="dense, conv, vector"):
        make_encoder("lstm", "paper", ATARI, 72)
    with pytest.raises(ValueError, match="paper, released"):
        make_encoder("dense", "tfq", ATARI, 72)
    with pytest.raises(ValueError, match=", ".join(NETWORKS)):
        make_classical("resnet", ATARI, 4)
    with pytest.raises(ValueError, match="positive int"):
        make_encoder("conv", "paper", ATARI, 0)
    with pytest.raises(ValueError, match="vector"):
        make_encoder("conv", "paper", VECTOR, 72)
    with pytest.raises(ValueError, match="flat"):
        make_encoder("vector", "paper", ATARI, 72)
    with pytest.raises(ValueError, match="channels-first"):
        make_encoder("conv", "paper", (4, 84, 84), 72)
    with pytest.raises(ValueError, match="channels-first"):
        make_classical("nature", (4, 84, 84), 4)
    with pytest.raises(ValueError, match="74x74"):
        make_encoder("conv", "released", (40, 40, 4), 48)
    with pytest.raises(ValueError, match="minatar"):
        make_classical("nature", MINATAR, 4)
    with pytest.raises(ValueError, match="mlp"):
        make_classical("mlp", ATARI, 4)


def test_modules_reject_too_small_frames():
    obs = jnp.zeros((1, *MINATAR))
    with pytest.raises(ValueError, match="at least 74x74"):
        ConvEncoder(n_outputs=4).init(jax.random.key(0), obs)
    with pytest.raises(ValueError, match="pool 16"):
        DenseEncoder(n_outputs=4, pool=16).init(jax.random.key(0), obs)
    with pytest.raises(ValueError, match="frames"):
        DenseEncoder(n_outputs=4).init(jax.random.key(0), jnp.zeros((3, 4)))


def test_uncovered_rows_by_hand():
    # 10 -> 8 -> 3: the 3x3 stride-2 conv reads rows 0..6 of 8, i.e. input rows 0..8 of 10
    assert uncovered_rows(10, ((16, 3, 1), (16, 3, 2))) == 1
    assert uncovered_rows(10, ((16, 3, 1), (16, 4, 2))) == 0
    # released Atari: 84 -> 13 (rows 0..79) -> 3 (conv1 rows 0..11) -> 1: input rows 0..73
    assert uncovered_rows(84, ((32, 8, 6), (64, 4, 4), (64, 3, 2))) == 10
    assert uncovered_rows(84, ((8, 8, 4), (16, 4, 2), (16, 3, 2))) == 0
    assert uncovered_rows(5, ((16, 8, 1),)) == 5


@pytest.mark.parametrize("arch", ["paper", "released"])
@pytest.mark.parametrize("kind", ["conv", "dense"])
def test_small_frame_encoders_read_every_pixel(kind, arch):
    """Every MinAtar pixel moves some output (the paddle lives in the bottom row)."""
    enc = make_encoder(kind, arch, MINATAR, 8)
    x = jnp.asarray(sample_obs(MINATAR, batch=4, seed=1))
    params = enc.init(jax.random.key(0), x)
    jac = jax.jacfwd(lambda v: enc.apply(params, v))(x)  # [4, 8, 4, 10, 10, 4]
    sensitivity = jnp.abs(jac).sum(axis=(0, 1, 2, 5))  # per (row, column)
    assert jac.shape == (4, 8, *x.shape)
    assert bool(jnp.all(sensitivity > 0)), np.argwhere(np.asarray(sensitivity) == 0)


def test_mlp_small_is_the_hybrids_cartpole_trunk_with_q_values():
    """mlp-small = the CartPole hybrids' vector trunk (16, 16) with Dense(A) where the
    hybrid has its circuit's angles: 386 parameters on CartPole, counted by hand."""
    model = make_classical("mlp-small", (4,), 2)
    params = model.init(jax.random.key(0), jnp.zeros((1, 4)))
    kernels = [leaf.shape for leaf in jax.tree_util.tree_leaves(params) if leaf.ndim == 2]
    assert kernels == [(4, 16), (16, 16), (16, 2)]
    assert param_count(params) == dense_p(4, 16) + dense_p(16, 16) + dense_p(16, 2) == 386
    hybrid = make_encoder("vector", "paper", (4,), 72)
    trunk = hybrid.init(jax.random.key(0), jnp.zeros((1, 4)))
    assert param_count(trunk) - dense_p(16, 72) == param_count(params) - dense_p(16, 2)
    with pytest.raises(ValueError, match="flat observation"):
        make_classical("mlp-small", MINATAR, 4)
