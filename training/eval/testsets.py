"""The project's standard test sets: names, seeds and the exact simulate commands.

Every set is ``celldepth-train simulate --out ROOT/NAME --count N --seed S`` with the flags
below (all: 300 planned contacts, the service planner's ``regions`` strategy) and is frozen
under NAME (celldepth.training.eval.manifest). NAME = BASE-TAG, TAG from the generator string
its dataset.json records (``celldepth-sim 2`` -> ``sim2``; a set imaged by the held-out image
model, ``celldepth-sim 2 + heldout-optics 1`` -> ``ho1-sim2``): a changed simulator or image
model makes new sets under new names; a frozen set is never regenerated in place.
``celldepth-train testset make --all --root data/test`` makes and freezes them all.

The held-out set is a scene family and a contrast mode the training recipe never sees:
``heldout_family`` / ``heldout_contrast`` under a ``held_out`` (or ``heldout``) key of
``training/configs/recipe.yaml``; without one, family ``neuron`` + contrast ``dic``. The
``heldout-optics`` set images the simulator's own scenes by the held-out image model
(celldepth.training.sim.heldout_optics), which no training part may use.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from celldepth.training.sim import GENERATOR_VERSION, heldout_optics
from celldepth.training.sim.config import DEFAULT_IMAGE_MODEL, generator_version

COMMON = ("--contacts", "300", "--contact-strategy", "regions")
RECIPE = Path(__file__).resolve().parents[1] / "configs" / "recipe.yaml"
DEFAULT_HELDOUT = ("neuron", "dic")


@dataclass(frozen=True)
class TestSetSpec:
    """One standard set: BASE name, what it tests, scene count, seed, simulate flags."""

    __test__ = False

    base: str
    purpose: str
    count: int
    seed: int
    flags: tuple[str, ...] = ()

    def generator(self, simulator: str = GENERATOR_VERSION) -> str:
        """The generator string the set's dataset.json records for the simulator version
        ``simulator`` (joined by the image model's version when the flags pick one)."""
        model = DEFAULT_IMAGE_MODEL
        for flag, value in zip(self.flags, self.flags[1:], strict=False):
            model = value if flag == "--image-model" else model  # the last one wins
        return generator_version(model, simulator)

    def name(self, generator: str = GENERATOR_VERSION) -> str:
        """BASE-TAG for the simulator version ``generator`` (module docstring)."""
        return f"{self.base}-{generator_tag(self.generator(generator))}"

    def simulate_args(self, out: str | Path) -> list[str]:
        """Arguments of ``celldepth-train simulate`` (after the subcommand) for this set (its
        flags after COMMON, so that they win)."""
        head = ["--out", str(out), "--count", str(self.count), "--seed", str(self.seed)]
        return [*head, *COMMON, *self.flags]


def generator_tag(version: str) -> str:
    """``celldepth-sim 2`` -> ``sim2``; other strings: their alphanumerics. Parts joined by
    ``+``: each added part ``NAME V`` as NAME's initials and V, before the first part's tag,
    so a name still ends in the simulator's (``celldepth-sim 2 + heldout-optics 1`` ->
    ``ho1-sim2``)."""
    first, *added = (part.strip() for part in version.split("+"))
    m = re.fullmatch(r"celldepth-sim\s+(\S+)", first)
    body = f"sim{m.group(1)}" if m else first
    tags = []
    for part in added:
        words, _, v = part.rpartition(" ")
        initials = "".join(w[0] for w in re.split(r"[^A-Za-z0-9]+", words) if w)
        tags.append(re.sub(r"[^A-Za-z0-9.]+", "", initials + v if words else part))
    return "-".join([*tags, re.sub(r"[^A-Za-z0-9.]+", "", body)])


def heldout_choice(path: Path = RECIPE) -> tuple[str, str, str]:
    """(family, contrast, where from) of the held-out set, see the module docstring."""
    if path.exists():
        import yaml

        data = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
        found = _find_heldout(data)
        if found is not None:
            return found[0], found[1], str(path.name)
    return DEFAULT_HELDOUT[0], DEFAULT_HELDOUT[1], "default (no choice in recipe.yaml)"


def _find_heldout(data: object) -> tuple[str, str] | None:
    """``held_out: {family, contrast}`` or ``heldout_family`` + ``heldout_contrast`` keys,
    at any depth of the YAML mapping."""
    if not isinstance(data, dict):
        return None
    norm = {re.sub(r"[^a-z]", "", str(k).lower()): v for k, v in data.items()}
    fam, con = norm.get("heldoutfamily"), norm.get("heldoutcontrast")
    if isinstance(fam, str) and isinstance(con, str):
        return fam, con
    block = norm.get("heldout")
    if isinstance(block, dict):
        inner = {re.sub(r"[^a-z]", "", str(k).lower()): v for k, v in block.items()}
        fam, con = inner.get("family"), inner.get("contrast")
        if isinstance(fam, str) and isinstance(con, str):
            return fam, con
    for value in data.values():
        hit = _find_heldout(value)
        if hit is not None:
            return hit
    return None


def standard(recipe: Path = RECIPE) -> list[TestSetSpec]:
    """The standard list, main set first."""
    fam, con, _ = heldout_choice(recipe)
    return [
        TestSetSpec(
            "bf-main",
            "bright field, HeLa, the headline set",
            60,
            2,
            ("--contrast", "brightfield", "--confluence", "0.3", "1.0"),
        ),
        TestSetSpec("phase", "phase contrast", 30, 3, ("--contrast", "phase")),
        TestSetSpec("dense", "high confluence", 30, 4, ("--confluence", "0.95", "1.0")),
        TestSetSpec("sparse", "sparse cells", 30, 5, ("--confluence", "0.2", "0.35")),
        TestSetSpec("40x", "40x objective (0.1465 µm/px)", 30, 6, ("--pixel-size", "0.1465")),
        TestSetSpec("hoffman", "Hoffman modulation contrast", 30, 7, ("--contrast", "hoffman")),
        TestSetSpec("dic", "DIC (Nomarski)", 30, 8, ("--contrast", "dic")),
        TestSetSpec(
            heldout_optics.IMAGE_MODEL,
            "held-out image model: HeLa and fibroblast scenes imaged by an independently "
            "written optics model (bright field, phase contrast, DIC)",
            30,
            10,
            (
                "--image-model",
                heldout_optics.IMAGE_MODEL,
                "--contrast",
                "mixed",
                "--family",
                "hela",
                "fibroblast",
            ),
        ),
        TestSetSpec(
            f"heldout-{fam}-{con}",
            f"held out: family {fam} and contrast {con}, never in the training recipe",
            30,
            9,
            ("--family", fam, "--contrast", con),
        ),
    ]


def by_name(specs: list[TestSetSpec], names: list[str]) -> list[TestSetSpec]:
    """The specs named (by full name or base); ValueError naming unknown ones."""
    known = {s.name(): s for s in specs} | {s.base: s for s in specs}
    bad = [n for n in names if n not in known]
    if bad:
        raise ValueError(f"--only: unknown {bad}; known: {', '.join(s.name() for s in specs)}")
    return list(dict.fromkeys(known[n] for n in names))
