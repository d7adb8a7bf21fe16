"""What every host-side env shares (Atari and gymnasium CartPole), without importing either:
the time-step record, the env protocols, per-env seeds, episode counters, action checks and
pickle-free codecs for saved env states."""

from __future__ import annotations

import base64
import json
from typing import Any, NamedTuple, Protocol, runtime_checkable

import numpy as np


class HostStep(NamedTuple):
    """One vector step of E host envs (numpy arrays with leading axis E).

    `obs` is what the agent sees next (a reset observation on an autoreset step); `info`
    holds `first`, `valid`, `episode_done`, `episode_return`, `episode_length` (and
    `raw_reward` for Atari)."""

    obs: np.ndarray
    reward: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    info: dict[str, np.ndarray]


@runtime_checkable
class HostEnv(Protocol):
    """E environments stepped together on the host, with next-step autoreset."""

    num_envs: int
    n_actions: int
    observation_shape: tuple[int, ...]

    def reset(self, seed: int | None = None) -> np.ndarray: ...

    def step(self, actions: Any) -> HostStep: ...

    def close(self) -> None: ...


@runtime_checkable
class SavableEnv(HostEnv, Protocol):
    """A host env whose running episodes can be saved (JSON-able, no pickles) and restored."""

    def get_state(self) -> dict[str, Any]: ...

    def set_state(self, state: dict[str, Any]) -> np.ndarray: ...


class ClosingEnv:
    """`with env:` closes the env on leaving the block."""

    def close(self) -> None:
        raise NotImplementedError

    def __enter__(self):
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def env_seeds(seed: int, num_envs: int) -> np.ndarray:
    """Distinct per-environment seeds in [0, 2^31) derived from one run seed."""
    state = np.random.SeedSequence(int(seed)).generate_state(num_envs, dtype=np.uint32)
    return (state & np.uint32(0x7FFFFFFF)).astype(np.int64)


def bytes_to_text(data: bytes) -> str:
    """Raw bytes (an emulator snapshot) as JSON-able base64 text."""
    return base64.b64encode(bytes(data)).decode("ascii")


def text_to_bytes(text: str) -> bytes:
    """The bytes `bytes_to_text` wrote (ValueError on anything else)."""
    if not isinstance(text, str):
        raise ValueError(f"expected base64 text, got {type(text).__name__}")
    return base64.b64decode(text.encode("ascii"), validate=True)


def array_to_json(a: np.ndarray) -> dict[str, Any]:
    """A numpy array as {"dtype", "shape", "data" (base64 of its raw bytes)}."""
    a = np.ascontiguousarray(a)
    return {"dtype": a.dtype.str, "shape": list(a.shape), "data": bytes_to_text(a.tobytes())}


def json_to_array(d: dict[str, Any]) -> np.ndarray:
    """The array `array_to_json` wrote (plain numeric dtypes only)."""
    if not isinstance(d, dict) or set(d) != {"dtype", "shape", "data"}:
        raise ValueError("not a saved array (expected dtype, shape, data)")
    dtype = np.dtype(d["dtype"])
    if dtype.kind not in "biuf":
        raise ValueError(f"saved array of dtype {dtype} refused (numbers only)")
    flat = np.frombuffer(text_to_bytes(d["data"]), dtype)
    return flat.reshape([int(n) for n in d["shape"]]).copy()


def rng_to_json(state: dict[str, Any]) -> str:
    """A numpy bit generator's `.state` dict as JSON text (arrays as lists, big ints exact)."""
    return json.dumps(state, default=lambda x: np.asarray(x).tolist())


def json_to_rng(text: str) -> dict[str, Any]:
    """The `.state` dict `rng_to_json` wrote (ValueError on anything else)."""
    try:
        state = json.loads(text)
    except (TypeError, json.JSONDecodeError) as err:
        raise ValueError(f"not a saved RNG state ({err})") from None
    if not isinstance(state, dict) or "bit_generator" not in state:
        raise ValueError("not a saved RNG state (no bit_generator)")
    return state


class EpisodeTracker:
    """Host-side running returns/lengths of E environments with next-step autoreset."""

    def __init__(self, num_envs: int) -> None:
        """Start with every environment at the first observation of an episode."""
        self.returns = np.zeros(num_envs, np.float64)
        self.lengths = np.zeros(num_envs, np.int64)
        self.pending_reset = np.zeros(num_envs, bool)

    def reset(self) -> None:
        """Forget running episodes (after a full reset)."""
        self.returns[:] = 0.0
        self.lengths[:] = 0
        self.pending_reset[:] = False

    def update(
        self, reward: np.ndarray, episode_done: np.ndarray, first: np.ndarray
    ) -> dict[str, np.ndarray]:
        """Add one step's raw rewards; return first/valid flags and finished-episode stats."""
        self.returns = np.where(first, 0.0, self.returns + reward)
        self.lengths = np.where(first, 0, self.lengths + 1)
        done = np.asarray(episode_done, bool) & ~first
        out = {
            "first": first.copy(),
            "valid": ~first,
            "episode_done": done,
            "episode_return": np.where(done, self.returns, 0.0).astype(np.float32),
            "episode_length": np.where(done, self.lengths, 0).astype(np.int32),
        }
        self.pending_reset = done.copy()
        return out

    def state(self) -> dict[str, list]:
        """The running counters as JSON-able lists."""
        return {"returns": self.returns.tolist(), "lengths": self.lengths.tolist(),
                "pending_reset": self.pending_reset.tolist()}

    def restore(self, state: dict[str, list]) -> None:
        """Put back `state()`'s counters."""
        self.returns = np.asarray(state["returns"], np.float64)
        self.lengths = np.asarray(state["lengths"], np.int64)
        self.pending_reset = np.asarray(state["pending_reset"], bool)


def check_actions(actions: Any, num_envs: int, n: int) -> np.ndarray:
    """Validate a batch of discrete actions and return it as int32."""
    a = np.asarray(actions)
    if a.shape != (num_envs,) or not np.issubdtype(a.dtype, np.integer):
        raise ValueError(
            f"actions must be an integer array of shape ({num_envs},), "
            f"got dtype {a.dtype} shape {a.shape}"
        )
    if a.size and (a.min() < 0 or a.max() >= n):
        raise ValueError(f"actions must lie in [0, {n}), got values in [{a.min()}, {a.max()}]")
    return a.astype(np.int32)
