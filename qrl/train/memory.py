"""How big an Atari replay buffer this machine can hold: `--buffer auto` and the refusal of
an explicit size that cannot fit."""

from __future__ import annotations

import os

from qrl.agents import frame_buffer as fbuf
from qrl.errors import ConfigError

FIT_FRACTION = 0.8   # an explicit --buffer is refused above this share of free memory
AUTO_FRACTION = 0.5  # --buffer auto leaves half for XLA and checkpoint writes (a save
                     # briefly holds a second copy of ~45% of the buffer: measured)
MIN_AUTO = 10_000    # below this a DQN buffer is not worth training with


def available_bytes() -> int | None:
    """Memory available now: the kernel's MemAvailable (free plus reclaimable page cache),
    else free pages; None where the OS says neither."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError):
        return None


def auto_buffer(wanted: int, seeds: int, num_envs: int,
                avail: int | None) -> tuple[int, str]:
    """(capacity per seed, one-line reason): `wanted` (the paper's 1M, or the run's length
    if shorter) where it fits in AUTO_FRACTION of `avail`, else the largest that does."""
    need = seeds * fbuf.memory_bytes(wanted, num_envs)
    if avail is None or need <= AUTO_FRACTION * avail:
        free = "" if avail is None else f", {avail / 2**30:.1f} GiB available"
        return wanted, (f"replay buffer: {wanted:,} frames per seed (auto: {seeds} x "
                        f"{need / seeds / 2**30:.2f} GiB fits{free})")
    per_frame = fbuf.memory_bytes(num_envs, num_envs) / num_envs
    fit = int(AUTO_FRACTION * avail / (seeds * per_frame)) // 10_000 * 10_000
    if fit < MIN_AUTO:
        raise ConfigError(
            f"even {MIN_AUTO:,} replay frames per seed do not fit in the "
            f"{avail / 2**30:.1f} GiB available for {seeds} seeds; use fewer --seeds")
    return fit, (f"replay buffer: {fit:,} frames per seed (auto: {wanted:,} would need "
                 f"{need / 2**30:.1f} GiB for {seeds} seeds, {avail / 2**30:.1f} GiB available; "
                 "pass --buffer N to choose)")


def check_fits(capacity: int, seeds: int, num_envs: int, avail: int | None) -> None:
    """Refuse a replay buffer that cannot fit in this machine's memory."""
    need = seeds * fbuf.memory_bytes(capacity, num_envs)
    if avail is not None and need > FIT_FRACTION * avail:
        raise ConfigError(
            f"the replay buffers need {need / 2**30:.1f} GiB ({seeds} seeds x "
            f"{capacity:,} frames x 7 KB) but {avail / 2**30:.1f} GiB is free; "
            "pass a smaller --buffer (or --buffer auto) or fewer --seeds"
        )
