"""Tests for the Atari frame buffer (qrl.agents.frame_buffer): stacks, masking, wrap, validity."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from qrl.agents import frame_buffer as fb

SHAPE = (2, 3)  # tiny frames keep the tests fast
_SAMPLE = jax.jit(fb.sample, static_argnums=2)


def SAMPLE(state, key, batch_size):  # noqa: N802
    """Jitted sampling, brought to numpy at once (indexing jax arrays one by one is slow)."""
    return jax.tree_util.tree_map(np.asarray, _SAMPLE(state, key, batch_size))
ADD = jax.jit(fb.add)


def _frame(value) -> np.ndarray:
    """A frame filled with one distinct value (so a stack's channels identify its frames)."""
    return np.full(SHAPE, value, np.uint8)


def _fill(steps, num_envs=1, capacity=None, stack_size=4, value=lambda t, e: t + 1):
    """Add `steps` = list of per-step dicts of length-E lists; return the buffer state."""
    capacity = capacity or 64 * num_envs
    state = fb.init(capacity, num_envs, SHAPE, stack_size)
    for t, step in enumerate(steps):
        state = ADD(
            state,
            jnp.asarray(np.stack([_frame(value(t, e)) for e in range(num_envs)])),
            jnp.asarray([t * num_envs + e for e in range(num_envs)], jnp.int32),  # id
            jnp.asarray(step.get("reward", [float(t)] * num_envs), jnp.float32),
            jnp.asarray(step.get("terminated", [False] * num_envs)),
            jnp.asarray(step.get("truncated", [False] * num_envs)),
            jnp.asarray(step.get("first", [t == 0] * num_envs)),
            jnp.asarray(step.get("valid", [True] * num_envs)),
        )
    return state


def _channels(obs: np.ndarray) -> list[int]:
    """The constant value of each channel of one [H, W, S] stack."""
    assert obs.shape == SHAPE + (obs.shape[-1],)
    for c in range(obs.shape[-1]):
        assert (obs[..., c] == obs[0, 0, c]).all()
    return [int(obs[0, 0, c]) for c in range(obs.shape[-1])]


def _only(state, t, env=0):
    """The same buffer but with only step t of stream `env` valid (to sample it exactly)."""
    valid = jnp.zeros_like(state.valid).at[env, t].set(True)
    return state.replace(valid=valid)


# An episode of 4 steps ending in termination, its terminal obs (action ignored: invalid),
# then a second episode: next-step autoreset as gymnasium's vector envs do it.
EPISODES = (
    [dict(first=[True])] + [dict(first=[False])] * 2 + [dict(first=[False], terminated=[True])]
    + [dict(first=[False], valid=[False])]
    + [dict(first=[True])] + [dict(first=[False])] * 4
)


@pytest.mark.parametrize(
    "t, obs, next_obs",
    [
        (0, [0, 0, 0, 1], [0, 0, 1, 2]),
        (1, [0, 0, 1, 2], [0, 1, 2, 3]),
        (3, [1, 2, 3, 4], [2, 3, 4, 5]),  # the terminal transition sees the terminal frame
        (5, [0, 0, 0, 6], [0, 0, 6, 7]),  # nothing of the previous episode leaks in
        (6, [0, 0, 6, 7], [0, 6, 7, 8]),
        (8, [6, 7, 8, 9], [7, 8, 9, 10]),
    ],
)
def test_stack_reconstruction_and_episode_masking(t, obs, next_obs):
    state = _fill(EPISODES)
    batch = SAMPLE(_only(state, t), jax.random.key(t), 3)
    for b in range(3):
        assert int(batch.action[b]) == t
        assert _channels(batch.obs[b]) == obs
        assert _channels(batch.next_obs[b]) == next_obs
    assert batch.obs.dtype == np.uint8 and batch.obs.shape == (3,) + SHAPE + (4,)
    assert bool(batch.terminated[0]) == (t == 3)
    assert float(batch.reward[0]) == t


def test_only_valid_indices_sampled():
    state = _fill(EPISODES)
    ids = np.asarray(SAMPLE(state, jax.random.key(0), 3000).action)
    # invalid: step 4 (ignored action), step 9 (newest: no next frame yet)
    assert set(ids.tolist()) == {0, 1, 2, 3, 5, 6, 7, 8}
    assert int(fb.num_valid(state)) == 8
    assert bool(fb.can_sample(state, 8)) and not bool(fb.can_sample(state, 9))


def test_empty_and_single_entry_cannot_sample():
    state = fb.init(16, 1, SHAPE)
    assert int(fb.num_valid(state)) == 0
    state = _fill([dict(first=[True])], capacity=16)
    assert int(fb.num_valid(state)) == 0  # o_1 is not written yet


def test_wrap_around_never_reads_overwritten_frames():
    # 6 entries per stream, 14 steps of one episode: steps 8..13 are retained.
    state = _fill([dict(first=[t == 0]) for t in range(14)], capacity=6)
    assert int(state.size) == 6 and int(state.pos) == 14 % 6
    batch = SAMPLE(state, jax.random.key(0), 500)
    ids = np.asarray(batch.action)
    assert set(ids.tolist()) == {11, 12}  # stacks of 8..11 and 9..12; 13 is the newest
    for b in range(20):
        t = int(ids[b])
        assert _channels(batch.obs[b]) == [t - 2, t - 1, t, t + 1]
        assert _channels(batch.next_obs[b]) == [t - 1, t, t + 1, t + 2]


def test_wrap_around_with_episode_start_inside():
    steps = [dict(first=[t in (0, 10)]) for t in range(14)]
    state = _fill(steps, capacity=6)
    batch = SAMPLE(_only(state, 11 % 6), jax.random.key(0), 2)
    assert int(batch.action[0]) == 11
    assert _channels(np.asarray(batch.obs[0])) == [0, 0, 11, 12]
    assert _channels(np.asarray(batch.next_obs[0])) == [0, 11, 12, 13]


def _reference(steps, num_envs, capacity, stack_size):
    """Plain-Python sampler spec: {id: (obs values, next values)} of every valid entry."""
    n = len(steps)
    per = capacity // num_envs
    oldest = max(0, n - per)
    wrapped = n > per
    table = {}
    for e in range(num_envs):
        first = [s["first"][e] for s in steps]
        valid = [s["valid"][e] for s in steps]

        def stack(end, e=e, first=first):
            out, alive = [], True
            for j in range(end, end - stack_size, -1):
                out.append(10 * e + j + 1 if alive and j >= oldest else 0)
                alive = alive and not first[j] and j != oldest
            return out[::-1]

        for t in range(oldest, n - 1):
            if valid[t] and (not wrapped or t - oldest >= stack_size - 1):
                table[t * num_envs + e] = (stack(t), stack(t + 1))
    return table


@pytest.mark.parametrize("capacity, stack_size", [(2 * 40, 4), (2 * 9, 4), (2 * 7, 2)])
def test_random_streams_match_reference(capacity, stack_size):
    rng = np.random.default_rng(capacity + stack_size)
    num_envs, n = 2, 30
    steps = []
    for t in range(n):
        first = [bool(t == 0 or rng.random() < 0.2) for _ in range(num_envs)]
        valid = [bool(rng.random() < 0.85) for _ in range(num_envs)]
        steps.append(dict(first=first, valid=valid))
    state = _fill(steps, num_envs, capacity, stack_size, value=lambda t, e: 10 * e + t + 1)
    table = _reference(steps, num_envs, capacity, stack_size)
    batch = SAMPLE(state, jax.random.key(capacity), 4000)
    ids = np.asarray(batch.action)
    assert set(ids.tolist()) == set(table)  # exactly the valid entries, each one reached
    assert int(fb.num_valid(state)) == len(table)
    for b in range(200):
        obs, nxt = table[int(ids[b])]
        assert _channels(batch.obs[b]) == obs
        assert _channels(batch.next_obs[b]) == nxt


def test_vmap_over_seeds_independent_buffers():
    seeds, num_envs = 3, 2
    init = jax.vmap(lambda _: fb.init(2 * 16, num_envs, SHAPE))
    states = init(jnp.arange(seeds))
    add = jax.jit(jax.vmap(fb.add))
    for t in range(6):
        frames = np.stack([
            np.stack([_frame(50 * s + 10 * e + t + 1) for e in range(num_envs)])
            for s in range(seeds)
        ])
        ones = jnp.ones((seeds, num_envs), bool)
        states = add(
            states, jnp.asarray(frames), jnp.full((seeds, num_envs), t, jnp.int32),
            jnp.zeros((seeds, num_envs)), ~ones, ~ones, ones * (t == 0), ones,
        )
    keys = jax.random.split(jax.random.key(3), seeds)
    batch = jax.jit(jax.vmap(fb.sample, (0, 0, None)), static_argnums=2)(states, keys, 64)
    assert batch.obs.shape == (seeds, 64) + SHAPE + (4,)
    for s in range(seeds):
        newest = np.asarray(batch.obs[s, :, 0, 0, -1]).astype(int)
        t = np.asarray(batch.action[s])
        assert set(((newest - 1 - t) // 10 // 5).tolist()) == {s}  # values from seed s only
        assert set((((newest - 1 - t) // 10) % 5).tolist()) == {0, 1}  # both streams
    assert not np.array_equal(np.asarray(batch.action[0]), np.asarray(batch.action[1]))


def test_memory_bytes():
    assert fb.memory_bytes(10, 2, (84, 84)) == 10 * (84 * 84 + 12)
    big = fb.memory_bytes(1_000_000)
    assert 7.0e9 < big < 7.1e9  # "about 7 GB per seed"
    state = fb.init(10, 2, (84, 84))
    stored = sum(x.size * x.dtype.itemsize for x in jax.tree_util.tree_leaves(state)
                 if x.ndim == 2 or x.ndim == 4)
    assert stored == fb.memory_bytes(10, 2, (84, 84))


def test_bad_input_raises_clear_errors():
    state = fb.init(16, 1, SHAPE)
    args = [jnp.zeros(1, jnp.int32), jnp.zeros(1), *(jnp.zeros(1, bool),) * 4]
    with pytest.raises(ValueError, match="uint8"):
        fb.add(state, jnp.zeros((1,) + SHAPE, jnp.float32), *args)
    with pytest.raises(ValueError, match="shape"):
        fb.add(state, jnp.zeros(SHAPE, jnp.uint8), *args)
    with pytest.raises(ValueError, match="capacity"):
        fb.init(8, 2, SHAPE)


_NTH = jax.jit(fb._nth_valid, static_argnums=2)


@pytest.mark.parametrize("n", [1, 5, fb.SEARCH_BLOCK, fb.SEARCH_BLOCK + 1, 3 * fb.SEARCH_BLOCK - 7])
@pytest.mark.parametrize("density", [0.0, 0.002, 0.5, 1.0])
def test_nth_valid_is_the_rth_true_entry(n, density):
    """The two-level search draws what one flat search over the whole mask draws: with the
    same r (the first draw of `randint(key, 0, #True)`), entry number r of the True ones in
    flat order (numpy's flatnonzero), N - 1 where none is True; the draws spread over all."""
    rng = np.random.default_rng(n)
    mask = rng.random(n) < density
    if density == 0.002:
        mask[-1] = True  # a lone True in the short last block
    key = jax.random.key(n)
    got = np.asarray(_NTH(jnp.asarray(mask), key, 512))
    true = np.flatnonzero(mask)
    r = np.asarray(jax.random.randint(key, (512,), 0, max(true.size, 1)))
    want = true[r] if true.size else np.full(512, n - 1)
    np.testing.assert_array_equal(got, want)
    if true.size > 1:
        assert np.unique(got).size > min(true.size, 512) // 4
