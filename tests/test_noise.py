"""Detector noise models, their option string, per-image seeding, and noisy conversions."""
import numpy as np
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from converters.episodes import EpisodeRecord, ObjectName
from converters.perception import Perception
from detectors import (
    Detection,
    DropNoise,
    ExactDetector,
    LabelNoise,
    NoiseError,
    NoisyDetector,
    ScaleNoise,
    SpuriousNoise,
    Vocabulary,
    parse_noise,
)
from vimagen.cli import app


def scene() -> np.ndarray:
    segm = np.full((128, 256), 255, np.uint8)
    segm[64:89, 118:139] = 5
    segm[20:41, 30:61] = 7
    return segm


VOCAB = Vocabulary.of({5: ("red", "letter V"), 7: ("wooden", "bowl")}, textures=("blue",), shapes=("cross",))


def test_option_string_is_parsed_ordered_and_checked():
    spec = parse_noise("drop=0.1, loc=0.5")
    assert spec.levels == (("drop", 0.1), ("loc", 0.5)) and spec.text() == "drop=0.1,loc=0.5"
    assert parse_noise("loc=0.5,drop=0.1") == spec  # applied in one fixed order whatever the string's
    assert parse_noise("").active is False and parse_noise(None).levels == ()
    assert parse_noise("loc=0.5", "prompt").on == ("prompt",)
    assert parse_noise("loc=0.2").with_level("loc", 0.8).text() == "loc=0.8"
    for bad, match in [("blur=1", "unknown noise kind 'blur'"), ("loc=-0.1", ">= 0"), ("drop=1.5", r"\[0, 1\]"),
                       ("loc", "no level"), ("loc=x", "not a number"), ("loc=1,loc=2", "twice")]:
        with pytest.raises(NoiseError, match=match):
            parse_noise(bad)
    with pytest.raises(NoiseError, match="--noise-on target 'scene'"):
        parse_noise("loc=0.1", "prompt,scene")


def test_each_noise_kind_is_seeded_and_does_what_it_says():
    segm, exact = scene(), ExactDetector()
    truth = exact.detect(segm, [5, 7])

    def run(make):
        return make(np.random.default_rng(11)).detect(segm, [5, 7]), make(np.random.default_rng(11)).detect(segm, [5, 7])

    a, b = run(lambda r: NoisyDetector(exact, 0.5, r))
    assert a == b and a != truth
    a, b = run(lambda r: ScaleNoise(exact, 0.5, r))
    assert a == b and a != truth
    for got, want in zip(a, truth):  # centre kept (to rounding), size changed
        assert abs((got.box[0] + got.box[2]) - (want.box[0] + want.box[2])) <= 2
    assert DropNoise(exact, 1.0, np.random.default_rng(0)).detect(segm, [5, 7]) == []
    assert DropNoise(exact, 0.0, np.random.default_rng(0)).detect(segm, [5, 7]) == truth
    kept = [len(DropNoise(exact, 0.5, np.random.default_rng(s)).detect(segm, [5, 7])) for s in range(200)]
    assert 0.4 < np.mean(kept) / 2 < 0.6
    extra = SpuriousNoise(exact, 1.0, np.random.default_rng(3), VOCAB).detect(segm, [5, 7])
    assert extra[:2] == truth and len(extra) == 3
    ghost = extra[2]
    assert ghost.obj_id < 0 and (ghost.texture, ghost.shape) not in VOCAB.names.values()
    x1, y1, x2, y2 = ghost.box
    assert 0 <= x1 <= x2 < 256 and 0 <= y1 <= y2 < 128
    swapped = LabelNoise(exact, 1.0, np.random.default_rng(4), VOCAB).detect(segm, [5, 7])
    for got, want in zip(swapped, truth):
        assert got.box == want.box
        name = (got.texture, got.shape)
        assert name != VOCAB.names[want.obj_id] and sum(x != y for x, y in zip(name, VOCAB.names[want.obj_id])) == 1


def test_composed_noise_wraps_in_order():
    spec = parse_noise("loc=0.3,drop=0.2,label=0.2,spurious=0.5,scale=0.1")
    d1 = spec.wrap(ExactDetector(), np.random.default_rng(5), VOCAB).detect(scene(), [5, 7])
    d2 = spec.wrap(ExactDetector(), np.random.default_rng(5), VOCAB).detect(scene(), [5, 7])
    assert d1 == d2 and all(isinstance(d, Detection) for d in d1)


def _ep(seed: int) -> EpisodeRecord:
    objs = [ObjectName(5, "letter V", "red"), ObjectName(7, "bowl", "wooden")]
    return EpisodeRecord(f"rotate-L1-{seed:07d}", "rotate", "L1", seed, "", "suction", objs, [], [], [])


def test_perception_is_seeded_per_episode_and_image_and_shares_draws_across_levels():
    segm = scene()
    low, high = Perception(noise=parse_noise("loc=0.2")), Perception(noise=parse_noise("loc=0.8"))

    def boxes(p, seed, t):
        return [d.box for d in p.for_observation(_ep(seed), t).detect(segm, [5, 7])]

    assert boxes(low, 1, 0) == boxes(low, 1, 0)  # same episode and image: same boxes on every call
    assert boxes(low, 1, 0) != boxes(low, 1, 1) or boxes(low, 1, 0) != boxes(low, 2, 0)
    truth = [d.box for d in ExactDetector().detect(segm, [5, 7])]
    # one draw scaled by the level: the high level moves each box (about) four times as far
    shift = lambda bs: np.array([[b[0] - t[0], b[1] - t[1]] for b, t in zip(bs, truth)], float)
    lo, hi = shift(boxes(low, 1, 0)), shift(boxes(high, 1, 0))
    assert np.all(np.abs(hi - 4 * lo) <= 3)
    only_prompt = Perception(noise=parse_noise("loc=0.8", "prompt"))
    assert boxes(only_prompt, 1, 0) == truth


def _humans(out) -> list[str]:
    rows = []
    for shard in sorted(out.glob("*.parquet")):
        rows += pq.ParquetFile(shard).read(columns=["conversations"]).column("conversations").to_pylist()
    return [r[0]["value"] for r in rows]


def test_convert_with_noise_is_reproducible_and_differs_from_exact(small_dataset, tmp_path):
    runner = CliRunner()
    outs = {}
    for name, extra in [("exact", []), ("noisy", ["--noise", "loc=0.8"]), ("again", ["--noise", "loc=0.8"])]:
        out = tmp_path / name
        r = runner.invoke(app, ["convert", str(small_dataset), "--format", "d-inbc", "--out", str(out), *extra])
        assert r.exit_code == 0, r.output
        outs[name] = _humans(out)
    assert outs["noisy"] == outs["again"]
    assert len(outs["noisy"]) == len(outs["exact"]) and outs["noisy"] != outs["exact"]
    for args, match in [(["--noise", "blur=1"], "unknown noise kind"), (["--noise", "loc=-1"], ">= 0"),
                        (["--format", "aux-b", "--noise", "loc=0.2"], "main formats")]:
        fmt = [] if "--format" in args else ["--format", "d-inbc"]
        r = runner.invoke(app, ["convert", str(small_dataset), *fmt, "--out", str(tmp_path / "bad"), *args])
        assert r.exit_code == 2 and match in r.output, r.output
        assert not (tmp_path / "bad").exists()
