"""pipelines.set_params: params.yaml's top-level keys set in place, comments kept, nothing
written on a bad assignment; `dvc exp run` is not used because it deletes an unfinished
stage's persisted outputs (the resume `make full` relies on)."""

from __future__ import annotations

import pytest
import yaml

from pipelines.set_params import main, set_params

TEXT = """# the pipeline's parameters
scale: demo              # test | demo | full | paper
workers: 2
variants_classic: [baseline, oracle_dagger]
nested:
  a: 1
"""


def test_keys_are_set_in_place_with_their_comments(tmp_path):
    p = tmp_path / "params.yaml"
    p.write_text(TEXT)
    set_params(p, ["scale=full", "variants_classic=[baseline,sobel_dagger,oracle_dagger]"])
    text = p.read_text()
    assert "scale: full              # test | demo | full | paper" in text
    assert text.startswith("# the pipeline's parameters\n")
    data = yaml.safe_load(text)
    assert data["variants_classic"] == ["baseline", "sobel_dagger", "oracle_dagger"]
    assert data["workers"] == 2 and data["nested"] == {"a": 1}
    set_params(p, ["scale=full"])  # idempotent: `make full` again after a kill
    assert p.read_text() == text


@pytest.mark.parametrize(
    "bad, hint",
    [
        ("scale", "key=value"),
        ("scales=full", "not a top-level key"),
        ("nested=3", "spans several lines"),
        ("workers=[[1]]", "flat list"),
        ("workers={a: 1}", "a scalar or a flat list"),
    ],
)
def test_a_bad_assignment_is_an_error_and_writes_nothing(tmp_path, monkeypatch, capsys, bad, hint):
    p = tmp_path / "params.yaml"
    p.write_text(TEXT)
    monkeypatch.chdir(tmp_path)
    assert main(["scale=full", bad]) == 2
    assert hint in capsys.readouterr().err
    assert p.read_text() == TEXT
