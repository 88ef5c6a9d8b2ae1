"""Run bookkeeping: a run folder belongs to one configuration; fingerprints and source hashes
are stable; JSON outputs are written whole."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mlnav.io import write_json_atomic
from mlnav.runs import (
    RUN_MARKER,
    claim_run_dir,
    code_version,
    fingerprint,
    release_run_dir,
    source_hash,
)


@pytest.mark.parametrize("key", ["eval.on_config_change", "train.on_config_change"])
def test_another_configuration_is_refused_naming_the_stages_override(tmp_path, key):
    out = tmp_path / "run"
    assert claim_run_dir(out, "aaaa", key=key) is False  # a new folder: claimed
    (out / "result.json").write_text("{}")
    assert claim_run_dir(out, "aaaa", key=key) is True  # the same config resumes
    with pytest.raises(ValueError, match=f"pass {key}=restart to discard it"):
        claim_run_dir(out, "bbbb", key=key)
    with pytest.raises(ValueError, match=f"{key}='keep' unknown; use one of error, restart"):
        claim_run_dir(out, "bbbb", "keep", key=key)
    assert claim_run_dir(out, "bbbb", "restart", key=key) is False
    assert [p.name for p in out.iterdir()] == [RUN_MARKER]  # the old result is gone


def test_a_released_folder_is_free_for_another_configuration(tmp_path):
    out = tmp_path / "run"
    claim_run_dir(out, "aaaa", key="eval.on_config_change")
    release_run_dir(out)
    assert not any(out.iterdir())
    assert claim_run_dir(out, "bbbb", key="eval.on_config_change") is False


def test_a_folder_with_foreign_files_is_not_claimed_silently(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(ValueError, match="another configuration"):
        claim_run_dir(tmp_path, "aaaa", key="eval.on_config_change")


def test_fingerprint_ignores_key_order_and_source_hash_names_parts():
    assert fingerprint({"a": 1, "b": [2, 3]}) == fingerprint({"b": [2, 3], "a": 1})
    assert fingerprint({"a": 1}) != fingerprint({"a": 2}) and len(fingerprint({})) == 16
    # Parts are sub-packages or modules of mlnav, in any order.
    assert source_hash("ace", "grid.py") == source_hash("grid.py", "ace")
    assert source_hash("ace") != source_hash("ace", "grid.py") != source_hash()
    assert isinstance(code_version(), str) and code_version()


def test_json_is_written_whole_with_numpy_values(tmp_path):
    path = tmp_path / "sub" / "m.json"
    write_json_atomic(path, {"n": np.int64(3), "x": np.float32(0.5), "v": np.arange(2)})
    assert json.loads(path.read_text()) == {"n": 3, "x": 0.5, "v": [0, 1]}
    assert [p.name for p in path.parent.iterdir()] == ["m.json"]  # no temporary file left


def test_code_version_is_dirty_for_code_not_for_params_yaml(tmp_path):
    """A checkout whose params.yaml differs from its commit (``make full`` sets it) is the
    commit's code; any other tracked change makes it dirty."""
    import subprocess

    def git(*args):
        subprocess.run(["git", *args], cwd=tmp_path, check=True, capture_output=True)

    git("init", "-q")
    (tmp_path / "params.yaml").write_text("scale: demo\n")
    (tmp_path / "a.py").write_text("x = 1\n")
    git("add", ".")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "c")
    sha = code_version(tmp_path)
    assert len(sha) == 40 and not sha.endswith("-dirty")
    (tmp_path / "params.yaml").write_text("scale: full\n")
    assert code_version(tmp_path) == sha
    (tmp_path / "a.py").write_text("x = 2\n")
    assert code_version(tmp_path) == sha + "-dirty"
