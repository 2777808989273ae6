"""The checkpoints the console offers: found under each root, described from their records, and a
directory that is not a whole model skipped rather than breaking the scan."""

import hashlib
import json

from mira_console.model_files import ModelFiles


def write_model(root, name: str, run: object | None, card: str = "") -> bytes:
    directory = root / name
    directory.mkdir(parents=True)
    weights = name.encode() * 10
    (directory / "last.pt").write_bytes(weights)
    if run is not None:
        (directory / "run.json").write_text(json.dumps(run))
    if card:
        (directory / "MODEL_CARD.md").write_text(card)
    return weights


def test_models_are_found_described_and_broken_ones_skipped(tmp_path):
    cell, shipped = tmp_path / "data" / "checkpoints", tmp_path / "checkpoints"
    taught = write_model(cell, "prig-taught", {"task": "place-red-in-green", "recipe_name": "mira"}, "# card\n")
    write_model(shipped, "block-insertion-10demos", None)
    write_model(cell, "broken", ["not", "a", "record"])
    (cell / "half").mkdir()  # no last.pt yet
    files = ModelFiles([cell, shipped, tmp_path / "missing"]).scan()
    assert [(f.name, f.task, f.recipe) for f in files] == [
        ("prig-taught", "place-red-in-green", "mira"),
        ("block-insertion-10demos", "block-insertion", ""),  # the task from the directory's name
    ]
    assert files[0].sha256 == hashlib.sha256(taught).hexdigest()[:16]
    assert files[0].summary()["has_card"] and "card" not in files[0].summary()
    assert not files[1].summary()["has_card"]
