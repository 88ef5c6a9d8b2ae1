"""Run folders: claimed for one configuration; errors name the stage's own override."""

import pytest

from mlnav.runs import RUN_MARKER, claim_run_dir, release_run_dir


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
