"""Training-seed stability: per-seed AP, mean and sample SD from eval JSONs, and the card section."""

import json

import pytest

from grare_sim.errors import DataError
from grare_sim.rerank.seed_stability import SECTION, card_section, load_eval, stability, write_card_section


def _eval(grare, det=(20.0, 30.0), masks="own"):
    suites = [{"suite": n, "frames": 4, "orders": {"detector": {"AP": d, "AP[pad]": d + 1},
                                                  "grare": {"AP": g, "AP[pad]": g + 2}}}
              for n, d, g in zip(("test-seen", "test-novel"), det, grare)]
    return {"detector": "antipodal", "seed": 0, "labels": "graspnet", "masks": masks, "lambda": 1.0, "suites": suites}


def test_mean_and_sample_sd_per_split_and_average():
    st = stability({7: _eval((24.0, 33.0)), 11: _eval((26.0, 35.0)), 13: _eval((28.0, 37.0))})
    rows = {(r["split"], r["metric"], r["what"]): r for r in st["rows"]}
    seen = rows[("test-seen", "AP", "GraRe")]
    assert seen["per_seed"] == [24.0, 26.0, 28.0] and seen["mean"] == pytest.approx(26.0)
    assert seen["sd"] == pytest.approx(2.0)  # sample SD (n - 1)
    avg = rows[("Average", "AP", "GraRe - detector")]
    assert avg["per_seed"] == pytest.approx([3.5, 5.5, 7.5]) and avg["sd"] == pytest.approx(2.0)
    assert rows[("Average", "AP[pad]", "GraRe")]["mean"] == pytest.approx(32.5)


def test_evaluations_that_differ_are_refused_in_one_line():
    with pytest.raises(DataError, match="seed 11's evaluation differs from seed 7's in masks"):
        stability({7: _eval((1.0, 2.0)), 11: _eval((1.0, 2.0), masks="truth")})
    with pytest.raises(DataError, match="at least two seeds"):
        stability({7: _eval((1.0, 2.0))})


def test_a_file_that_is_not_an_eval_json_is_named(tmp_path):
    bad = tmp_path / "bench.json"
    bad.write_text(json.dumps({"orders": []}))
    with pytest.raises(DataError, match="bench.json: not a grare-sim eval JSON"):
        load_eval(bad)


def test_the_card_section_goes_before_reproduce_and_replaces_an_earlier_one(tmp_path):
    card = tmp_path / "card.md"
    card.write_text("# card\n\n## Test AP\n\nx\n\n## Reproduce\n\ny\n")
    st = stability({7: _eval((24.0, 33.0)), 11: _eval((26.0, 35.0))})
    write_card_section(card, card_section(st, "a command."))
    write_card_section(card, card_section(st, "another command."))
    text = card.read_text()
    assert text.count(SECTION) == 1 and "another command." in text and "a command." not in text.replace("another", "")
    assert text.index(SECTION) < text.index("## Reproduce") and text.rstrip().endswith("y")
