"""A learning rate per layer group (Freinberger et al.'s protocol): the groups, and the
optimizer against independent Adams, one per group at its own rate."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from experiments import cartpole
from qrl.agents.config import DDQNConfig
from qrl.agents.layer_groups import layer_groups
from qrl.agents.update import make_optimizer
from qrl.errors import ConfigError
from qrl.models.qnetwork import ModelConfig, make_q_network
from qrl.train.config import RunConfig

MINATAR = (10, 10, 4)


def _params(shape, **model):
    net = make_q_network(ModelConfig(**model), shape, 3)
    return net.init(jax.random.key(0), jnp.zeros((1, *shape)))


def _flat_labels(params):
    labels = layer_groups(params)
    return {"/".join(str(getattr(k, "key", k)) for k in path): v for path, v in
            jax.tree_util.tree_leaves_with_path(labels)}


def test_groups_of_the_hybrids_and_a_classical_network():
    reup = _flat_labels(_params(MINATAR, variant="C5D", arch="reupload", layers=2,
                                input_scaling=True))
    assert reup["params/encoder/trunk/Conv_0/kernel"] == "trunk"
    assert reup["params/encoder/trunk/Dense_0/kernel"] == "angles"  # Dense(n L) -> angles
    assert reup["params/encoder/trunk/Dense_0/bias"] == "angles"
    assert reup["params/circuit_weights"] == reup["params/input_scale"] == "circuit"
    assert reup["params/head/kernel"] == "head"
    paper = _flat_labels(_params((4,), variant="D5Q", output_scaling=True))
    assert [paper[f"params/encoder/Dense_{k}/kernel"] for k in range(3)] == [
        "trunk", "trunk", "angles"]
    assert paper["params/output_scale"] == "circuit"
    mlp = _flat_labels(_params((4,), variant="mlp"))
    assert [mlp[f"params/Dense_{k}/kernel"] for k in range(3)] == ["trunk", "trunk", "head"]


def test_one_optimizer_equals_an_adam_per_group_at_its_rate():
    params = _params(MINATAR, variant="C5D", arch="reupload", layers=2)["params"]
    rates = {"trunk": 1e-4, "angles": 1e-3, "circuit": 3e-2, "head": 1e-2}
    agent = DDQNConfig(lr_schedule="constant", learning_rate=1e-3, lr_trunk=rates["trunk"],
                       lr_circuit=rates["circuit"], lr_head=rates["head"])
    opt = make_optimizer(agent)
    state = opt.init(params)
    labels = layer_groups(params)
    refs = {g: optax.adam(r) for g, r in rates.items()}
    ref_params = {g: jax.tree_util.tree_map(lambda p, lab, g=g: p if lab == g else None,
                                            params, labels) for g in rates}
    ref_states = {g: refs[g].init(ref_params[g]) for g in rates}
    mine = params
    for step in range(3):
        grads = jax.tree_util.tree_map(
            lambda p, s=step: jax.random.normal(jax.random.key(s), p.shape), params)
        updates, state = opt.update(grads, state, mine)
        mine = optax.apply_updates(mine, updates)
        for g in rates:
            gg = jax.tree_util.tree_map(lambda x, lab, g=g: x if lab == g else None,
                                        grads, labels)
            upd, ref_states[g] = refs[g].update(gg, ref_states[g], ref_params[g])
            ref_params[g] = optax.apply_updates(ref_params[g], upd)
    for g in rates:
        ours = jax.tree_util.tree_map(lambda p, lab, g=g: p if lab == g else None, mine,
                                      labels)
        for a, b in zip(jax.tree_util.tree_leaves(ours),
                        jax.tree_util.tree_leaves(ref_params[g]), strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-8)
    # the circuit moved 30x as far as the angles' Dense would at the base rate
    moved = jnp.abs(mine["circuit_weights"] - params["circuit_weights"]).max()
    assert 2e-2 < float(moved) < 1e-1


def test_config_files_name_only_the_rates_set_and_refuse_them_with_a_grid():
    args = cartpole.parser().parse_args(["--variant", "D5D"])
    plain = cartpole.config_from_args(args)
    groups = {"lr_trunk", "lr_angles", "lr_circuit", "lr_head"}
    assert not groups & set(plain.to_dict()["agent"])
    args = cartpole.parser().parse_args(["--variant", "D5D", "--lr-circuit", "1e-2"])
    config = cartpole.config_from_args(args)
    saved = config.to_dict()["agent"]
    assert saved["lr_circuit"] == 1e-2 and "lr_head" not in saved
    assert RunConfig.from_dict(config.to_dict()).agent == config.agent
    with pytest.raises(ConfigError, match="take one --lr"):
        cartpole.config_from_args(cartpole.parser().parse_args(
            ["--variant", "D5D", "--lr", "1e-3", "3e-4", "--lr-head", "1e-2"]))
    with pytest.raises(ConfigError, match="lr_head"):
        dataclasses.replace(config.agent, lr_head=0.0)
