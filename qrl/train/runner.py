"""Start or resume a run: pick the loop for the env backend, save the config first."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from qrl.errors import ConfigError
from qrl.models.qnetwork import resolve_model
from qrl.train.config import RunConfig


def prepare_out(config: RunConfig, out: Path, resume: bool) -> None:
    """A fresh run refuses a folder that already holds a run; a resume needs one."""
    out = Path(out)
    if resume:
        if not (out / "config.json").is_file():
            raise ConfigError(f"--resume {out}: no run there (missing config.json)")
        return
    if (out / "config.json").exists():
        raise ConfigError(f"{out} already holds a run; continue it with --resume {out}, "
                         "or choose another --out")
    config.save(out)


def run(config: RunConfig, out: Path, resume: bool = False, **kwargs: Any) -> dict[str, Any]:
    """Train per `config` into `out` and return results.json's content."""
    config.check()
    config = dataclasses.replace(config, model=resolve_model(config.model))
    out = Path(out)
    prepare_out(config, out, resume)
    if config.env.backend == "jax":
        from qrl.train.jax_loop import train_jax

        return train_jax(config, out, resume, **kwargs)
    from qrl.train.host_loop import train_host

    return train_host(config, out, resume, **kwargs)
