"""The one run driver both loops share: budget, resume, evaluation schedule and seeds,
checkpoint/stop (signals, wall time, step limit), final evaluation and metric logging.

A loop only supplies a `Stepper`: "advance n vector steps" and "evaluate on fresh envs".
Clocks: a vector step moves each of a seed's E envs one agent step (`frame_skip` frames),
so a run of `total_frames` takes exactly ceil(total_frames / (E * frame_skip)) steps.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import jax
import numpy as np

from qrl.errors import ConfigError
from qrl.train.bookkeeping import RunBook
from qrl.train.checkpoint import Checkpoints
from qrl.train.config import RunConfig
from qrl.train.control import Diverged, Interrupted, stop_on_signals
from qrl.train.divergence import KeepGood, health, params_of
from qrl.train.safe_files import check_tree


@dataclass(frozen=True)
class Episode:
    """One finished training episode of seed `seed`, ended by vector step `step`."""

    seed: int
    step: int
    episode_return: float
    length: int
    epsilon: float | None  # None: the loop has none (PPO; the record leaves it out)
    stats: dict[str, float | None]  # td_loss, mean_q, lr over the updates since the last


@dataclass
class Advance:
    """What `Stepper.advance` reports: finished episodes (in order) and diverged seeds."""

    episodes: list[Episode] = field(default_factory=list)
    diverged: list[int] = field(default_factory=list)


class Stepper(Protocol):
    """A loop's side of a run: a device state plus the two ways it moves."""

    state: Any  # the checkpointed pytree (leaves with a leading seed axis)
    # optional: `loss_key`, the stats' loss the health check reads ("td_loss" if absent),
    # and `loss_name`, how messages call it ("TD loss")

    def advance(self, step: int, n: int) -> Advance:
        """Run vector steps step+1 .. step+n (n <= config.chunk_steps)."""
        ...

    def evaluate(self, seed: int) -> np.ndarray:
        """[seeds, eval_episodes] returns on fresh envs at eval_epsilon (no buffer writes)."""
        ...

    def save_meta(self) -> dict[str, Any]:
        """JSON-able loop state besides `state` (host env states)."""
        ...

    def restore(self, state: Any, meta: dict[str, Any]) -> None:
        """Continue from a checkpoint's state and meta."""
        ...


def frames_per_step(config: RunConfig) -> int:
    """Emulator frames per seed in one vector step."""
    return config.env.num_envs * config.frame_skip


def total_steps(config: RunConfig) -> int:
    """Vector steps of the whole run: the budget, exactly (rounded up to whole steps)."""
    return -(-config.total_frames // frames_per_step(config))


def eval_seed(config: RunConfig, step: int, final: bool = False) -> int:
    """The seed of the evaluation after `step` vector steps (the final one its own)."""
    state = np.random.SeedSequence([config.seed, step, int(final), 0xE7A1]).generate_state(1)
    return int(state[0] & 0x7FFFFFFF)


def next_chunk(config: RunConfig, step: int, next_eval_step: int | None,
               stop_at: int | None) -> int:
    """Steps to run now: to the next chunk boundary, evaluation, stop or end of budget."""
    n = min(config.chunk_steps - step % config.chunk_steps, total_steps(config) - step)
    for target in (next_eval_step, stop_at):
        if target is not None and target > step:
            n = min(n, target - step)
    return n


def kept_message(book: RunBook, guard: KeepGood, skipped: str | None,
                 loss_name: str = "TD loss") -> str:
    """What the NaN stop leaves to resume from, said as it is."""
    latest = book.checkpoints.latest()
    if latest is None:
        return ("no checkpoint was kept (none was saved before the divergence): start again "
                "with a lower learning rate")
    h = guard.kept or {}
    norm, loss = h.get("param_norm"), h.get("loss")
    what = f"{checkpoint_at(book, latest)} is kept"
    if norm is not None:
        what += f" (finite parameters, norm {norm:.3g}"
        what += f", mean {loss_name} {loss:.3g})" if loss is not None else ")"
    if skipped:
        what += f"; {skipped}"
    return what + ": resume it with a lower learning rate in config.json"


def once_per_step(episodes: list[Episode]) -> list[dict[str, float | None]]:
    """Each episode's stats, with `updates` kept only by the first episode of its seed and
    vector step (episodes ending together share one step's updates: summed over records,
    each update counts once)."""
    seen: set[tuple[int, int]] = set()
    out = []
    for ep in episodes:
        key = (ep.seed, ep.step)
        out.append(ep.stats if key not in seen or "updates" not in ep.stats
                   else {**ep.stats, "updates": 0})
        seen.add(key)
    return out


def drive(config: RunConfig, out: Path, stepper: Stepper, resume: bool = False,
          stop_after_steps: int | None = None, from_step: int | None = None,
          verified_step: int | None = None) -> dict[str, Any]:
    """Run (or resume) `stepper` into `out` per `config`; returns results.json's content.
    A resume continues from checkpoint `from_step` if given (else the newest); without a
    checkpoint it starts again and its records with it."""
    fps, total = frames_per_step(config), total_steps(config)
    meta: dict[str, Any] = {}
    if from_step is not None and not resume:
        raise ConfigError("--from-step goes with --resume")
    if resume:
        check_tree(out, "checkpoints")
        ckpt = Checkpoints(Path(out) / "checkpoints")
        step = ckpt.latest() if from_step is None else from_step
        if from_step is not None and from_step not in ckpt.steps():
            saved = ", ".join(map(str, ckpt.steps())) or "none"
            ckpt.close()
            raise ConfigError(f"--from-step {from_step}: no such checkpoint in {out} "
                              f"(saved: {saved})")
        if step is not None:
            if step != verified_step:  # the runner checks it before the run says anything
                ckpt.verify(step)
            newer = [s for s in ckpt.steps() if s > step]
            # restore into shapes only, and let the fresh state go first: a resumed Atari
            # run held three copies of its buffer (13.3 GB peak for a 5.3 GB one, OOM)
            stepper.state = jax.tree.map(
                lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype,
                                               sharding=getattr(x, "sharding", None)),
                stepper.state)
            state, meta = ckpt.restore(stepper.state, step, verify=False)
            stepper.restore(state, meta)
            for s in newer:  # going back: the later steps are no longer this run's
                ckpt.delete(s)
        ckpt.close()
    book = RunBook(config, out, meta or None)
    guard = KeepGood(meta)
    if guard.norm0 is None:  # a fresh run: judge by the initial parameters
        guard.norm0 = health(params_of(stepper.state), []).param_norm or None
    losses: list[float] = []  # TD (or the stepper's) losses logged since the last save
    loss_key = getattr(stepper, "loss_key", "td_loss")
    loss_name = getattr(stepper, "loss_name", "TD loss")
    skipped: str | None = None
    step = int(meta.get("step", 0))
    every = config.eval_every_frames
    next_eval = int(meta.get("next_eval", every))
    save_every = config.chunk_steps * config.checkpoint_every_chunks
    try:
        with stop_on_signals() as stop:
            while step < total:
                eval_step = -(-next_eval // fps) if every else None
                n = next_chunk(config, step, eval_step, stop_after_steps)
                result = stepper.advance(step, n)
                step += n
                frames = step * fps
                if result.diverged:
                    raise Diverged(f"the {loss_name} or parameters became NaN/inf for "
                                   f"seed(s) {result.diverged} by frame {frames}; "
                                   + kept_message(book, guard, skipped, loss_name))
                book.advance(frames)
                for ep, stats in zip(result.episodes, once_per_step(result.episodes),
                                     strict=True):
                    extra = {**stats, "epsilon": ep.epsilon, "fps": round(book.fps, 1)}
                    if ep.epsilon is None:
                        del extra["epsilon"]
                    book.episode(ep.seed, ep.step * fps, ep.episode_return, ep.length, extra)
                    if ep.stats.get(loss_key) is not None or ep.stats.get("updates"):
                        losses.append(ep.stats.get(loss_key))
                if every and frames >= next_eval:
                    book.evaluation(frames, stepper.evaluate(eval_seed(config, step)))
                    while next_eval <= frames:
                        next_eval += every
                limit = stop_after_steps is not None and step >= stop_after_steps
                if (step % save_every == 0 or step == total or stop or limit
                        or book.save_due()):
                    h = health(params_of(stepper.state), losses)
                    why = guard.why_not(h)
                    if why is None:
                        with stop.held():  # a second Ctrl-C waits for the manifest
                            book.save(step, stepper.state,
                                      {"step": step, "next_eval": next_eval,
                                       **guard.keep(h), **stepper.save_meta()})
                        losses, skipped = [], None
                    elif skipped is None:
                        skipped = f"step {step} was not saved: {why}"
                        print(f"warning: {skipped}; the previous checkpoint stays the newest",
                              file=sys.stderr)
                if stop:
                    raise Interrupted(f"stopped by signal {stop.signal} at frame {frames}; "
                                      + last_good(book, out))
                if limit:
                    raise Interrupted(f"stopped after {step} steps at frame {frames}; "
                                      + last_good(book, out))
            final = stepper.evaluate(eval_seed(config, total, final=True))
            book.evaluation(book.frames, final)
            results = book.finish(final, getattr(stepper, "agent", None))  # for the bill
    except KeyboardInterrupt:  # a second Ctrl-C outside a save: at once
        message = "stopped at once by a second signal; " + last_good(book, out)
        book.close(failing=True)
        raise Interrupted(message) from None
    except BaseException:
        book.close(failing=True)
        raise
    book.close()
    return results


def last_good(book: RunBook, out: Path) -> str:
    """Which checkpoint a stopped run continues from, said as it is."""
    latest = book.checkpoints.latest()
    if latest is None:
        return f"no checkpoint was saved yet: --resume {out} starts it again"
    return f"{checkpoint_at(book, latest)}, with its checksums, is the last good one: " \
           f"continue with --resume {out}"


def checkpoint_at(book: RunBook, step: int) -> str:
    """A checkpoint named by the frame it holds (per seed, the unit of the progress bar and
    of --total-frames) and by its step (vector steps: the name of its folder)."""
    return f"the checkpoint at frame {step * frames_per_step(book.config)} (step {step})"
