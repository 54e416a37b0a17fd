"""McapLog's fast paths write exactly what the general ones write: the direct Message-record path
against mcap's Writer.add_message, and JsonTemplate / write_template against write(dict)."""

from __future__ import annotations

import math
import random
from pathlib import Path

import numpy as np
import pytest

from sitl_common.mcap_log import Const, JsonTemplate, McapLog, read_messages

SCHEMA = {"type": "object"}
LAYOUT = [
    ("t", "number"), ("v", 3), ("ok", "bool"), ("fixed", Const([math.nan, 1, "x"])),
    ("tf", [("frame", Const("ned")), ("q", [("w", "number"), ("x", "number")])]),
]


def _write_log(path: Path, direct: bool, seed: int) -> None:
    rng = random.Random(seed)
    template = JsonTemplate(LAYOUT)
    with McapLog(path, flush_period_ns=7_000_000, chunk_size_bytes=3000, profile="test") as log:
        if not direct:
            log._direct = None  # force Writer.add_message
        channels = [log.channel(f"/c{i}", f"s{i % 2}", SCHEMA) for i in range(4)]
        t_ns = 0
        for step in range(3000):
            t_ns += rng.choice([0, 1_000_000, 2_000_000])
            ch = rng.choice(channels)
            values = (t_ns / 1e9, rng.uniform(-5, 5), rng.choice([0.0, -0.0, math.nan]), step, rng.random() < 0.5,
                      rng.choice([1.0, np.float64(0.5)]), rng.uniform(-1, 1))
            if step % 3 == 0:
                log.write_template(ch, t_ns, template, values)
            elif step % 3 == 1:
                log.write(ch, t_ns, template.to_dict(values))
            else:
                log.write_raw(ch, t_ns, b'{"raw":%d}' % step)
            if step == 1500:
                log.flush()
                log.metadata("m", {"k": "v"})


def test_direct_path_writes_the_same_file_as_writer_add_message(tmp_path: Path) -> None:
    fast, slow = tmp_path / "fast.mcap", tmp_path / "slow.mcap"
    _write_log(fast, direct=True, seed=7)
    _write_log(slow, direct=False, seed=7)
    assert fast.read_bytes() == slow.read_bytes()
    messages = list(read_messages(fast))
    assert len(messages) == 3000


def test_direct_path_is_on_with_the_installed_mcap(tmp_path: Path) -> None:
    with McapLog(tmp_path / "a.mcap") as log:
        assert log._direct is not None


def test_template_text_is_the_encoder_text() -> None:
    import json

    from sitl_common.mcap_log import _replace_non_finite

    # McapLog.write's encoding: compact separators, non-finite → null.
    encoder = json.JSONEncoder(separators=(",", ":"), check_circular=False, allow_nan=False)
    template = JsonTemplate(LAYOUT)
    rng = random.Random(3)
    for _ in range(5000):
        values = (rng.uniform(-1e6, 1e6), rng.choice([0.0, -0.0, 1e-300, 1e300, 123456.0]), 2,
                  rng.getrandbits(70), rng.random() < 0.5, rng.random(), rng.choice([0, -1, 2.5]))
        assert template.format(values) == encoder.encode(_replace_non_finite(template.to_dict(values)))


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, np.float64(1.0), np.int64(2)])
def test_template_declines_what_json_cannot_take_verbatim(bad) -> None:
    template = JsonTemplate(LAYOUT)
    assert template.format((1.0, bad, 2.0, 3.0, True, 0.5, 0.25)) is None


def test_template_order_picks_values() -> None:
    template = JsonTemplate([("a", "number"), ("b", 2)], order=(2, 0, 1))
    assert template.format((10, 20, 30)) == '{"a":30,"b":[10,20]}'
    with pytest.raises(ValueError):
        JsonTemplate([("a", "number")], order=(0, 1))
