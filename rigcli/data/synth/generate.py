"""Pick a category family in the proportions of artist-rigged collections and generate a model."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from rigcli.data.synth import animals, humanoid, objects
from rigcli.data.synth.draft import Draft, SynthSample, finish

# Family -> (generator, share of samples). Articulation-XL is about half characters and
# anthropomorphic figures, a quarter animals and creatures, the rest objects and plants.
FAMILIES: dict[str, tuple[Callable[[np.random.Generator], Draft], float]] = {
    "humanoid": (humanoid.sample_humanoid, 0.45),
    "quadruped": (animals.sample_quadruped, 0.15),
    "bird": (animals.sample_bird, 0.07),
    "aquatic": (animals.sample_aquatic, 0.08),
    "serpent": (animals.sample_serpent, 0.05),
    "arthropod": (animals.sample_arthropod, 0.06),
    "plant": (objects.sample_plant, 0.05),
    "mechanism": (objects.sample_mechanism, 0.09),
}


def generate(seed: int, family: str | None = None) -> SynthSample:
    """The procedural model for `seed`: the same seed always gives the same model."""
    rng = np.random.default_rng(seed)
    names = list(FAMILIES)
    if family is None:
        shares = np.array([FAMILIES[n][1] for n in names])
        family = names[rng.choice(len(names), p=shares / shares.sum())]
    elif family not in FAMILIES:
        raise ValueError(f"unknown family {family!r}; choose from {', '.join(names)}")
    return finish(FAMILIES[family][0](rng), rng, seed)
