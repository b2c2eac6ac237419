"""--detector-kwargs: parsing, checking, and where the options go (config hash, detector, one-line errors)."""

import pytest

from grare_sim.bench.config import BenchConfig

from grare_sim.bench.run import _config
from grare_sim.detectors.base import make_detector, parse_detector_kwargs
from grare_sim.errors import ConfigError
from grare_sim.rundir import config_hash


def test_values_read_as_numbers_flags_none_or_text():
    assert parse_detector_kwargs(None) == {} and parse_detector_kwargs(" ") == {}
    got = parse_detector_kwargs("checkpoint=/w/checkpoint-rs.tar, threads=1,scale=0.5,nms=false,x=none,camera=kinect")
    assert got == {"checkpoint": "/w/checkpoint-rs.tar", "threads": 1, "scale": 0.5, "nms": False, "x": None,
                   "camera": "kinect"}
    assert isinstance(got["threads"], int) and isinstance(got["scale"], float)


@pytest.mark.parametrize("text,words", [("checkpoint", "key=value"), ("=3", "key=value"), ("a b=1", "key=value"),
                                        ("a=1,a=2", "twice")])
def test_malformed_options_fail_in_one_line(text, words):
    with pytest.raises(ConfigError, match=words) as e:
        parse_detector_kwargs(text)
    assert "\n" not in str(e.value)


def test_unknown_option_names_the_option():
    with pytest.raises(ConfigError, match="has no option 'chekpoint'; valid options: .*max_candidates.*seed"):
        make_detector("antipodal", chekpoint="x")


def test_bench_config_checks_and_hashes_the_options():
    base = BenchConfig(suite="smoke", physics="p")
    assert base.to_dict()["detector_kwargs"] == {}
    cfg = BenchConfig(suite="smoke", physics="p", detector_kwargs={"checkpoint": "a.tar"})
    cfg.validate()
    assert cfg.to_dict()["detector_kwargs"] == {"checkpoint": "a.tar"}
    assert config_hash(cfg.to_dict()) != config_hash(base.to_dict())
    assert _config(cfg.to_dict()) == cfg and _config(base.to_dict()) == base
    for bad, words in (({"max_candidates": 5}, "--max-candidates"), ({"seed": 1}, "--seed"),
                       ({"a": [1]}, "must be a number"), ({"1a": 1}, "must be a name")):
        with pytest.raises(ConfigError, match=words):
            BenchConfig(suite="smoke", physics="p", detector_kwargs=bad).validate()


def test_cli_passes_the_options_to_the_detector(capsys):
    from grare_sim import cli

    assert cli.main(["eval", "--detector", "antipodal", "--suite", "smoke", "--frames", "1", "--orders", "detector",
                     "--detector-kwargs", "bogus=1", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "has no option 'bogus'" in err[0]


def test_dataset_reproduce_command_carries_the_options():
    from grare_sim.rerank.commands import _dataset_commands

    manifest = {"detector": "eg", "labels": "pad", "masks": "own", "runs": [
        {"suite": "train", "frames": 4, "seed": 0, "detector_kwargs": {"max_candidates": 50, "checkpoint": "w.tar"}}]}
    (cmd,) = _dataset_commands(manifest, "data/eg")
    assert "--max-candidates 50" in cmd and "--detector-kwargs checkpoint=w.tar" in cmd


def test_probe_and_dataset_refuse_bad_options_in_one_line(tmp_path, capsys):
    from grare_sim import cli

    for argv in (["dataset", "--suite", "smoke", "--frames", "1", "--out", str(tmp_path / "d"),
                  "--detector-kwargs", "nope"],
                 ["probe", "--suite", "smoke", "--frames", "1", "--out", str(tmp_path / "p.jsonl"),
                  "--detector-kwargs", "a=1,a=2"]):
        assert cli.main(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "--detector-kwargs" in err[0]
    assert not (tmp_path / "d").exists() and not (tmp_path / "p.jsonl").exists()
