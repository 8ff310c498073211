"""What a training set holds: its category mix, joint and bone counts, mesh sizes (cf. the paper's Fig. 2)."""

from __future__ import annotations

import os
from collections import Counter
from dataclasses import dataclass

import numpy as np
import PIL.Image
import PIL.ImageDraw

from rigcli.data.dataset import iter_samples


@dataclass
class DatasetStats:
    """Per-sample joint and vertex counts `(N,)` and the samples per category."""

    categories: Counter
    joints: np.ndarray
    vertices: np.ndarray

    @property
    def bones(self) -> np.ndarray:
        return self.joints - 1


def dataset_stats(folder: str | os.PathLike) -> DatasetStats:
    """Counts over every shard of `folder`, read one shard at a time."""
    categories, joints, vertices = Counter(), [], []
    for sample in iter_samples(folder):
        categories[sample.category or "unknown"] += 1
        joints.append(len(sample.rig.skeleton))
        vertices.append(len(sample.rig.mesh.vertices))
    return DatasetStats(categories, np.array(joints, np.int64), np.array(vertices, np.int64))


def histogram(values: np.ndarray, width: int = 10) -> list[tuple[int, int, int]]:
    """(first, last, count) per bin of `width` integers: 1-10, 11-20, ... up to the largest value."""
    values = np.asarray(values, np.int64)
    edges = np.arange(1, max(int(values.max(initial=1)), 1) + width + 1, width)
    counts, _ = np.histogram(values, bins=edges)
    last = int(np.flatnonzero(counts).max(initial=0))
    return [(int(a), int(a) + width - 1, int(c)) for a, c in zip(edges[: last + 1], counts[: last + 1])]


def histogram_png(bins: list[tuple[int, int, int]], path: str | os.PathLike) -> None:
    """Save the bone-count bins as a bar chart (counts above the bars, ranges below), drawn with PIL."""
    bar, gap, margin, height = 44, 8, 40, 300
    image = PIL.Image.new("RGB", (2 * margin + len(bins) * (bar + gap), height + 3 * margin), "white")
    draw = PIL.ImageDraw.Draw(image)
    top = max(count for _, _, count in bins) or 1
    base = margin + height
    for i, (first, last, count) in enumerate(bins):
        left = margin + i * (bar + gap)
        draw.rectangle([left, base - height * count / top, left + bar, base], fill=(70, 110, 180))
        draw.text((left + bar / 2, base - height * count / top - 4), str(count), fill="black", anchor="md")
        draw.text((left + bar / 2, base + 6), f"{first}-{last}", fill="black", anchor="ma")
    draw.line([margin, base, image.width - margin, base], fill="black")
    draw.text((image.width / 2, base + margin), f"bones per model ({sum(c for _, _, c in bins)} models)",
              fill="black", anchor="ma")
    image.save(path)
