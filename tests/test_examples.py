"""The cache of artist rigs as the skeleton heads see them: made once, made again when stale."""

from __future__ import annotations

import torch

import rigcli.skeleton.examples as examples


class Trunk:
    def __init__(self, digest: str) -> None:
        self.value = digest

    def digest(self) -> str:
        return self.value


def test_a_cache_is_made_again_for_another_selector_trunk_or_an_older_format(tmp_path, monkeypatch) -> None:
    for name in ("a", "b"):
        (tmp_path / f"{name}_rig.txt").write_text("")
    made = []
    monkeypatch.setattr(examples, "rig_example", lambda selector, folder, name: made.append(name) or (selector.value, name))
    cache = tmp_path / "examples.pt"

    assert examples.load_rig_examples(Trunk("one"), tmp_path, (), cache) == [("one", "a"), ("one", "b")]
    assert examples.load_rig_examples(Trunk("one"), tmp_path, (), cache) == [("one", "a"), ("one", "b")]
    assert made == ["a", "b"]  # the second read made nothing
    assert examples.load_rig_examples(Trunk("two"), tmp_path, ("b",), cache) == [("two", "a")]
    torch.save({"a": ("old", "a")}, cache)  # as caches were saved before they had a key
    assert examples.load_rig_examples(Trunk("two"), tmp_path, (), cache) == [("two", "a"), ("two", "b")]
    assert made == ["a", "b", "a", "a", "b"]
