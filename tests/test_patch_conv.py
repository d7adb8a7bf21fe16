"""PatchConv (a conv as one dot over image patches) against flax's own nn.Conv: the same
parameters, the same initial values, the same outputs and gradients, vmapped over seeds."""

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from qrl.models.classical import make_classical
from qrl.models.encoders import make_encoder
from qrl.models.patch_conv import PatchConv


@pytest.mark.parametrize("shape,features,kernel,stride", [
    # CI time: the 8x8/4 conv and an odd frame stay in make test
    pytest.param((2, 10, 10, 4), 16, 3, 1, marks=pytest.mark.slow),
    pytest.param((3, 8, 8, 16), 16, 4, 2, marks=pytest.mark.slow), ((2, 21, 21, 3), 8, 8, 4),
    ((1, 9, 11, 2), 5, 3, 2)])
def test_patch_conv_is_flax_conv(shape, features, kernel, stride):
    x = jax.random.normal(jax.random.PRNGKey(0), shape)
    ref = nn.Conv(features, (kernel, kernel), strides=(stride, stride), padding="VALID")
    got = PatchConv(features, kernel, stride)
    # everything jitted: eagerly, each op (PatchConv has k*k slices) compiles its own program
    params = jax.jit(lambda k, x: jax.tree.map(  # a nonzero bias, so that a dropped bias shows
        lambda p: p + 0.1 * jax.random.normal(jax.random.PRNGKey(2), p.shape),
        ref.init(k, x)))(jax.random.PRNGKey(1), x)
    assert (jax.tree.structure(jax.eval_shape(got.init, jax.random.PRNGKey(1), x))
            == jax.tree.structure(params))
    np.testing.assert_allclose(jax.jit(got.apply)(params, x), jax.jit(ref.apply)(params, x),
                               atol=2e-5)

    def loss(module):
        return lambda p, x: jnp.sum(jnp.sin(module.apply(p, x)))

    ref_g = jax.jit(jax.grad(loss(ref), argnums=(0, 1)))(params, x)
    got_g = jax.jit(jax.grad(loss(got), argnums=(0, 1)))(params, x)
    for a, b in zip(jax.tree.leaves(got_g), jax.tree.leaves(ref_g), strict=True):
        np.testing.assert_allclose(a, b, atol=1e-4, rtol=1e-4)


@pytest.mark.parametrize("build,frame", [
    (lambda conv: make_classical("minatar", (10, 10, 4), 3, conv), (10, 10, 4)),
    pytest.param(lambda conv: make_encoder("conv", "paper", (10, 10, 4), 72, conv), (10, 10, 4),
                 marks=pytest.mark.slow),
    pytest.param(lambda conv: make_encoder("conv", "paper", (84, 84, 4), 72, conv), (84, 84, 4),
                 marks=pytest.mark.slow)])  # 84x84: CI time; 8x8/4 is tested at 21x21
def test_conv_networks_agree_across_impls_under_seed_vmap(build, frame):
    """Identical parameter trees and initial values; outputs and gradients agree when two
    seeds' networks are vmapped (the MinAtar loop's layout, where PatchConv pays)."""
    xla, patches = build("xla"), build("patches")
    obs = jax.random.uniform(jax.random.PRNGKey(3), (2, 5, *frame))
    keys = jax.random.split(jax.random.PRNGKey(4), 2)
    p_x = jax.jit(jax.vmap(lambda k: xla.init(k, obs[0, :1])))(keys)
    p_p = jax.jit(jax.vmap(lambda k: patches.init(k, obs[0, :1])))(keys)
    for a, b in zip(jax.tree.leaves(p_x), jax.tree.leaves(p_p), strict=True):
        np.testing.assert_array_equal(a, b)

    def grads(net):
        return jax.jit(jax.vmap(jax.value_and_grad(
            lambda p, o: jnp.sum(net.apply(p, o) ** 2))))(p_x, obs)

    (v_x, g_x), (v_p, g_p) = grads(xla), grads(patches)
    np.testing.assert_allclose(v_p, v_x, rtol=1e-4)
    for a, b in zip(jax.tree.leaves(g_p), jax.tree.leaves(g_x), strict=True):
        np.testing.assert_allclose(a, b, rtol=2e-3, atol=1e-4)

