"""How a node's ``weights`` parameter names a model file (`graspseg_ros.paths.resolve_weights`)."""
from __future__ import annotations

import pytest

from graspseg_ros.paths import resolve_weights, weights_file


def test_empty_means_the_shipped_default():
    assert resolve_weights("", "fast_uois.pt") == weights_file("fast_uois.pt")
    assert resolve_weights("  ", "grasp_net.pt") == weights_file("grasp_net.pt")


def test_a_bare_name_picks_a_shipped_file_and_a_path_is_taken_as_it_is(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert resolve_weights("grasp_net.pt", "fast_uois.pt") == weights_file("grasp_net.pt")
    own = tmp_path / "mine.pt"
    own.write_bytes(b"x")
    assert resolve_weights(str(own), "fast_uois.pt") == own
    assert resolve_weights("mine.pt", "fast_uois.pt").resolve() == own  # a file here wins over the shipped ones


def test_a_missing_file_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        resolve_weights(str(tmp_path / "nope" / "w.pt"), "fast_uois.pt")
    with pytest.raises(FileNotFoundError, match="not found"):
        resolve_weights("no_such_weights.pt", "fast_uois.pt")
