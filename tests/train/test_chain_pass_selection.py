"""The chain-pass replay's option sets: each pass's policy, or the one kept from before."""

from __future__ import annotations

from pathlib import Path

import pytest

from benchmarks.chain_pass_selection import snapshot_paths


def test_an_option_a_pass_did_not_fine_tune_keeps_its_earlier_policy(tmp_path: Path) -> None:
    for name in ("option_1_first", "option_2_first", "option_2_chain0", "option_2_chain1"):
        (tmp_path / f"{name}.zip").write_bytes(b"")
    sets = snapshot_paths(tmp_path, ["1", "2"], rounds=2)
    assert [[Path(p).name for p in s] for s in sets] == [
        ["option_1_first.zip", "option_2_first.zip"],
        ["option_1_first.zip", "option_2_chain0.zip"],  # the first option is never re-tuned
        ["option_1_first.zip", "option_2_chain1.zip"],
    ]
    (tmp_path / "option_1_first.zip").unlink()
    with pytest.raises(FileNotFoundError, match="option_1_first.zip"):
        snapshot_paths(tmp_path, ["1", "2"], rounds=2)
