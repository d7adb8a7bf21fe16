"""--buffer auto: the paper's size where it fits, else the largest that fits; explicit sizes
that cannot fit are refused."""

import pytest

from qrl.train.memory import AUTO_FRACTION, auto_buffer, check_fits

GIB = 2**30
PER_FRAME = 84 * 84 + 12  # bytes: one uint8 frame plus action, reward and four flags


def test_auto_keeps_the_paper_size_where_it_fits():
    size, note = auto_buffer(1_000_000, seeds=1, num_envs=1, avail=64 * GIB)
    assert size == 1_000_000
    assert "1,000,000 frames per seed" in note and "fits" in note


def test_auto_shrinks_to_what_fits_with_headroom():
    avail = int(22.3 * GIB)
    size, note = auto_buffer(1_000_000, seeds=5, num_envs=1, avail=avail)
    by_hand = int(0.5 * avail / (5 * PER_FRAME)) // 10_000 * 10_000  # 330,000
    assert size == by_hand == 330_000
    assert 5 * size * PER_FRAME <= AUTO_FRACTION * avail
    assert "1,000,000 would need 32.9 GiB" in note and "22.3 GiB available" in note


def test_auto_refuses_when_nothing_useful_fits():
    with pytest.raises(ValueError, match="use fewer --seeds"):
        auto_buffer(1_000_000, seeds=5, num_envs=1, avail=100 * 2**20)


def test_explicit_size_that_cannot_fit_is_refused():
    with pytest.raises(ValueError, match="32.9 GiB"):
        check_fits(1_000_000, seeds=5, num_envs=1, avail=int(22.3 * GIB))
    check_fits(100_000, seeds=5, num_envs=1, avail=int(22.3 * GIB))  # 3.3 GiB: fine


def test_cli_default_is_auto_and_saved_in_the_config(monkeypatch):
    from experiments import atari

    monkeypatch.setattr("qrl.train.memory.available_bytes", lambda: int(22.3 * GIB))
    args = atari.parser().parse_args(["--variant", "D10Q"])
    config = atari.config_from_args(args)
    assert config.agent.buffer_size == 330_000 and config.seeds == 5
    assert config.buffer_note.startswith("replay buffer: 330,000")
    assert config.to_dict()["buffer_note"] == config.buffer_note
    explicit = atari.config_from_args(atari.parser().parse_args(["--buffer", "50000"]))
    assert explicit.agent.buffer_size == 50_000
    short = atari.config_from_args(atari.parser().parse_args(["--frames", "20000"]))
    assert short.agent.buffer_size == 5_000  # never more than the run stores


def test_available_bytes_reads_the_kernels_figure():
    from qrl.train.memory import available_bytes

    with open("/proc/meminfo") as f:
        kib = next(int(line.split()[1]) for line in f if line.startswith("MemAvailable:"))
    assert abs(available_bytes() - kib * 1024) < 512 * 2**20  # the same figure, moments apart
