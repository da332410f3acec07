"""The model cards cite their weights right: every abbreviated sha256 (`first…last`) in a card is the
start and end of a file's sha256 that the kept models' records hold."""

import json
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CARDS = [*ROOT.glob("src/worldplan/pretrained/CARD.md"), *ROOT.glob("benchmarks/models/*/CARD.md"),
         *ROOT.glob("benchmarks/results/**/card.md")]
ABBREVIATED = re.compile(r"\b([0-9a-f]{6,})…([0-9a-f]{6,})\b")
FULL = re.compile(r"\b[0-9a-f]{64}\b")


def known_hashes() -> set[str]:
    """Every sha256 in the shipped and kept models' card.json and weights.json."""
    files = [*ROOT.glob("src/worldplan/pretrained/card.json"), *ROOT.glob("benchmarks/models/*/*.json")]
    return {h for f in files for h in FULL.findall(f.read_text())}


def test_every_abbreviated_hash_in_a_card_is_a_kept_files():
    hashes = known_hashes()
    cited = [(card, m.group(1), m.group(2)) for card in CARDS for m in ABBREVIATED.finditer(card.read_text())]
    assert cited, "no card cites a hash"
    wrong = [(str(card.relative_to(ROOT)), f"{a}…{b}") for card, a, b in cited
             if not any(h.startswith(a) and h.endswith(b) for h in hashes)]
    assert not wrong, wrong


def test_the_shipped_card_names_the_shipped_files():
    card = json.loads((ROOT / "src/worldplan/pretrained/card.json").read_text())
    from worldplan.files import sha256_file

    for name, entry in card["files"].items():
        assert sha256_file(ROOT / "src/worldplan/pretrained" / name) == entry["sha256"], name
