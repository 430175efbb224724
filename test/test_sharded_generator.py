"""Tests of the sharded generator base (sim_bridge.datasets.sharded) with a generator that needs no pybullet."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from sim_bridge.datasets import sharded
from sim_bridge.datasets.sharded import ShardedParams, ShardGenerator


class NoiseImages(ShardGenerator):
    """Views of random numbers drawn from the scene's stream; counts one scene and its pixel sum per scene."""

    GENERATOR = "test.noise_images"
    WRITES_COUNTS = True
    RECORDS_RUNS = True

    def scene_views(self, scene_index: int) -> tuple[list[dict[str, np.ndarray]], dict[str, Any]]:
        rng = self.params.scene_rng(scene_index)
        views = [{"depth": rng.integers(0, 1000, (self.params.height, self.params.width)).astype(np.uint16),
                  "object_keys": np.array([f"noise/{scene_index}"])} for _ in range(self.params.views_per_scene)]
        return views, {"scenes": 1, "pixel_sum": int(sum(int(v["depth"].sum()) for v in views))}


def make(out: Path, num_scenes: int = 3, **kwargs: Any) -> sharded.GenerationReport:
    params = ShardedParams(num_scenes=num_scenes, views_per_scene=2, width=16, height=16, shard_size=2,
                           seed=kwargs.pop("seed", 4))
    return sharded.generate(NoiseImages, params, out, workers=1, progress=False, **kwargs)


def shard_state(folder: Path) -> dict[str, tuple[bytes, int]]:
    return {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in sorted(folder.glob("shard_*.npz"))}


def test_a_rerun_skips_finished_shards_and_remakes_only_missing_ones(tmp_path: Path) -> None:
    out = tmp_path / "set"
    first = make(out)
    assert (first.shards_written, first.shards_skipped, first.views_written) == (3, 0, 6)
    info = json.loads((out / "manifest.json").read_text())
    assert info["complete"] and info["totals"]["scenes"] == 3 and info["totals"]["views"] == 6
    assert info["objects"]["keys"] == ["noise/0", "noise/1", "noise/2"]
    before = shard_state(out)
    again = make(out)
    assert (again.shards_written, again.shards_skipped, again.counts) == (0, 3, {})
    assert shard_state(out) == before  # not rewritten: same bytes and modification times
    (out / "shard_00001.npz").unlink()
    (out / "shard_00002.npz").write_bytes(b"damaged")
    (out / "shard_00000.npz.tmp77").write_bytes(b"half-written")
    partial = make(out)
    assert (partial.shards_written, partial.shards_skipped) == (2, 1)
    assert {k: v[0] for k, v in shard_state(out).items()} == {k: v[0] for k, v in before.items()}
    assert not list(out.glob("*.tmp*"))
    assert json.loads((out / "manifest.json").read_text())["totals"] == info["totals"]
    grown = make(out, num_scenes=4)  # a set grows: its first shards stay
    assert (grown.shards_written, grown.shards_skipped, grown.totals["scenes"]) == (1, 3, 4)
    assert len(json.loads((out / "manifest.json").read_text())["runs"]) == 3


def test_a_folder_made_with_other_arguments_or_by_another_generator_is_refused(tmp_path: Path) -> None:
    out = tmp_path / "set"
    make(out)
    before = shard_state(out)
    with pytest.raises(ValueError, match=r"other parameters \(seed\)"):
        make(out, seed=5)
    assert shard_state(out) == before
    info = json.loads((out / "manifest.json").read_text())
    (out / "manifest.json").write_text(json.dumps(dict(info, generator="another")))
    with pytest.raises(ValueError, match="another generator"):
        make(out)
    remade = make(out, seed=5, resume=False)
    assert remade.shards_written == 3 and shard_state(out).keys() == before.keys()
    assert {k: v[0] for k, v in shard_state(out).items()} != {k: v[0] for k, v in before.items()}


def test_a_time_limit_leaves_shards_for_a_later_call(tmp_path: Path) -> None:
    out = tmp_path / "set"
    limited = make(out, max_minutes=1e-9)
    assert (limited.shards_written, limited.shards_left) == (0, 3)
    info = json.loads((out / "manifest.json").read_text())
    assert not info["complete"] and info["shards"] == [] and "runs" in info and info["runs"] == []
    rest = make(out)
    assert rest.shards_written == 3 and json.loads((out / "manifest.json").read_text())["complete"]


def test_scene_streams_depend_on_seed_scene_and_salt_only() -> None:
    draw = lambda *key: sharded.scene_rng(*key).integers(1 << 30, size=4).tolist()  # noqa: E731
    assert draw(1, 2, 3) == draw(1, 2, 3)
    assert len({tuple(draw(*k)) for k in ((1, 2, 3), (2, 2, 3), (1, 3, 3), (1, 2, 4))}) == 4
    params = ShardedParams(num_scenes=5, views_per_scene=2, shard_size=4)
    assert [list(params.shard_scenes(k)) for k in range(params.num_shards)] == [[0, 1], [2, 3], [4]]
    assert [params.shard_views(k) for k in range(params.num_shards)] == [4, 4, 2]
