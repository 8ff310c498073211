"""Render the procedural generator's models: a preview per family and seed, and a labelled contact sheet.

    python examples/render_synth.py OUT_FOLDER [--seeds 0 1 2] [--size 384] [--sheet docs/synth_families.png]

Each preview shows the model from the front and the side, coloured by its exact skinning weights.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from PIL import Image, ImageDraw, ImageFont

from rigcli.data.synth.generate import FAMILIES, generate
from rigcli.export.preview import BACKGROUND, preview_image, write_image


def contact_sheet(tiles: list[Image.Image], labels: list[str], columns: int) -> Image.Image:
    """The tiles (all one size) in a grid, row by row, each under a band with its label."""
    width, height = tiles[0].size
    band = max(14, height // 9)
    rows = -(-len(tiles) // columns)
    sheet = Image.new("RGB", (columns * width, rows * (height + band)), BACKGROUND)
    draw = ImageDraw.Draw(sheet)
    font = ImageFont.load_default(round(band * 0.6))
    for index, (tile, label) in enumerate(zip(tiles, labels)):
        x, y = index % columns * width, index // columns * (height + band)
        sheet.paste(tile, (x, y + band))
        draw.text((x + band // 3, y + band // 2), label, fill=(40, 40, 40), font=font, anchor="lm")
        draw.rectangle([x, y, x + width - 1, y + height + band - 1], outline=(200, 200, 200))
    return sheet


def compact(image: Image.Image) -> Image.Image:
    """256 colours without dithering: the flat shading and background compress several times smaller."""
    return image.quantize(256, dither=Image.Dither.NONE)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path, help="folder for the PNGs")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0], help="seeds to render for every family")
    parser.add_argument("--size", type=int, default=384, help="pixels per panel side")
    parser.add_argument("--columns", type=int, default=2, help="contact sheet columns")
    parser.add_argument("--sheet", type=Path, help="where to write the contact sheet (default OUT/contact_sheet.png)")
    args = parser.parse_args()

    args.out.mkdir(parents=True, exist_ok=True)
    tiles, labels = [], []
    for family in FAMILIES:
        for seed in args.seeds:
            start = time.perf_counter()
            rig = generate(seed, family).rig
            generated = time.perf_counter()
            image = preview_image(rig, args.size)
            rendered = time.perf_counter()
            write_image(compact(image), args.out / f"{family}_{seed}.png")
            bones = len(rig.skeleton.bones)
            print(
                f"{family} seed {seed}: {bones} bones, {len(rig.mesh.faces):,} faces; "
                f"generated in {generated - start:.2f} s, rendered in {rendered - generated:.2f} s"
            )
            tiles.append(image)
            labels.append(f"{family}  ·  {bones} bones" + (f"  ·  seed {seed}" if len(args.seeds) > 1 else ""))
    sheet = args.sheet or args.out / "contact_sheet.png"
    write_image(compact(contact_sheet(tiles, labels, args.columns)), sheet)
    print(f"wrote {sheet} ({sheet.stat().st_size / 1024:.0f} KB)")


if __name__ == "__main__":
    main()
