"""Data loss and silent wrong results (issue 11, items 1-6), driven from the CLI: an incomplete source is refused
unless --allow-partial, nothing vimagen did not write is deleted, a resume keeps only what matches its recorded
size and hash, a killed conversion's leftovers are cleaned and reported, and validate cross-checks meta.json,
manifest and shards. Every refusal is one line on stderr, no traceback, the directory left as it was."""
import fcntl
import hashlib
import json
import os
import shlex
import shutil

import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from converters.validate import validate_converted
from vimagen.cli import app
from vimagen.generation.manifest import load_manifest
from vimagen.generation.validate import validate

runner = CliRunner()
GENERATE = ["generate", "--tasks", "rotate,visual_manipulation", "--n", "4", "--unit-size", "1", "--workers", "1"]


def invoke(*args):
    """The CLI in this process. A conversion here runs in this process too (--workers 1 unless told): what these
    tests prove does not depend on worker processes (test_converters and test_convert_kill run a pool)."""
    args = [str(a) for a in args]
    if args[0] == "convert" and "--workers" not in args:
        args += ["--workers", "1"]
    return runner.invoke(app, args)


def one_line_error(result, text: str, code: int = 2) -> str:
    """The refusal's single stderr line (checked: exit code, one line, no traceback, names `text`)."""
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert result.exit_code == code, result.output
    assert len(lines) == 1 and "Traceback" not in result.output, result.output
    assert text in lines[0], lines[0]
    return lines[0]


def snapshot(path) -> dict[str, str]:
    """Every file under `path` with its SHA-256: what "left as it was" compares."""
    return {str(p.relative_to(path)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(path.rglob("*")) if p.is_file()}


def shards(path) -> dict[str, str]:
    return {k: v for k, v in snapshot(path).items() if k.endswith(".parquet") and "/" not in k}


def flip_a_byte(path, offset: int = 200) -> None:
    data = bytearray(path.read_bytes())
    data[offset] ^= 0xFF
    path.write_bytes(bytes(data))


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    out = tmp_path_factory.mktemp("hard") / "src"
    result = invoke(*GENERATE, "--out", out)
    assert result.exit_code == 0, result.output
    return out


@pytest.fixture(scope="module")
def conversion(source, tmp_path_factory):
    out = tmp_path_factory.mktemp("hardconv") / "conv"
    result = invoke("convert", source, "--format", "d-inbc", "--out", out, "--export", "llara,internvl")
    assert result.exit_code == 0, result.output
    return out


@pytest.fixture
def copy(tmp_path):
    def make(path, name="copy"):
        dest = tmp_path / name
        shutil.copytree(path, dest)
        return dest

    return make


def make_incomplete(path) -> str:
    """Undo the last unit of a finished generation, as a run interrupted before it would leave it."""
    manifest = json.loads((path / "manifest.json").read_text())
    name = sorted(manifest["units"])[-1]
    del manifest["units"][name]
    manifest["complete"] = False
    (path / "manifest.json").write_text(json.dumps(manifest))
    (path / name).unlink()
    for extra in ("meta.json", "README.md"):
        (path / extra).unlink()
    return name


# ------------------------------------------------------------------- 1: incomplete sources are refused
def test_convert_refuses_an_incomplete_source(source, copy, tmp_path):
    src = copy(source)
    missing = make_incomplete(src)
    line = one_line_error(invoke("convert", src, "--format", "d-inbc", "--out", tmp_path / "c"), "incomplete")
    assert missing in line and "3 of 4 shards" in line and "--allow-partial" in line and "vimagen generate" in line
    assert not (tmp_path / "c").exists()


def test_convert_refuses_a_source_being_generated(source, copy, tmp_path):
    src = copy(source)
    make_incomplete(src)
    fd = os.open(src, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)  # what a running `vimagen generate` holds
        result = invoke("convert", src, "--format", "d-inbc", "--out", tmp_path / "c")
        one_line_error(result, "still being generated")
        problems = validate(src)
        assert any("being written by a running vimagen generate" in p for p in problems), problems
    finally:
        os.close(fd)
    assert not (tmp_path / "c").exists()


def test_allow_partial_converts_what_exists_and_says_so(source, copy, tmp_path):
    src = copy(source)
    missing = make_incomplete(src)
    result = invoke("convert", src, "--format", "d-inbc", "--out", tmp_path / "c", "--allow-partial")
    assert result.exit_code == 0, result.output
    meta = json.loads((tmp_path / "c" / "meta.json").read_text())
    assert meta["complete"] and meta["allow_partial"] and meta["missing"] == [missing]
    assert meta["source"]["complete"] is False and missing not in meta["shards"] and len(meta["shards"]) == 3


def test_source_without_manifest_or_with_a_changed_shard_is_refused(source, copy, tmp_path):
    src = copy(source, "nomanifest")
    (src / "manifest.json").unlink()
    one_line_error(invoke("convert", src, "--format", "d-inbc", "--out", tmp_path / "c"), "has no manifest.json")
    assert invoke("convert", src, "--format", "d-inbc", "--out", tmp_path / "c", "--allow-partial").exit_code == 0

    src = copy(source, "flipped")
    name = sorted(shards(src))[0]
    flip_a_byte(src / name)
    line = one_line_error(invoke("convert", src, "--format", "d-inbc", "--out", tmp_path / "d"), name)
    assert "SHA-256" in line and "regenerate" in line
    assert not (tmp_path / "d").exists()


def rewrite_shard(path, name: str, change) -> None:
    """Rewrite shard `name` of dataset `path` with `change(rows)` applied, and fix its size and SHA-256 in the
    manifest: an edit that hashes alone cannot see."""
    import pyarrow as pa

    shard = path / name
    table = pq.read_table(shard)
    rows = table.to_pylist()
    change(rows)
    pq.write_table(pa.Table.from_pylist(rows, schema=table.schema), shard)
    edit_json(path / "manifest.json", lambda m: m["units"][name].update(
        bytes=shard.stat().st_size, sha256=hashlib.sha256(shard.read_bytes()).hexdigest()))


def test_convert_of_a_manifest_planning_more_shards_is_one_line(source, copy, tmp_path):
    import shlex

    src = copy(source)
    edit_json(src / "manifest.json", lambda m: m.update(units_planned=m["units_planned"] + 1))
    line = one_line_error(invoke("convert", src, "--format", "d-inbc", "--out", tmp_path / "c"), "plans 5 shards")
    assert "was edited" in line and "vimagen generate" in line and not (tmp_path / "c").exists()
    command = shlex.split(line.split("`")[1])[1:]  # the fix it names: the generation's own command resumes it
    assert invoke(*command, "--out", src).exit_code == 0
    assert load_manifest(src).units_planned == 4 and validate(src) == []


def test_convert_of_a_nan_action_names_the_episode_and_writes_nothing(source, copy, tmp_path):
    src = copy(source)
    name = sorted(shards(src))[0]
    rewrite_shard(src, name, lambda rows: rows[0]["actions"][0].update(pose1_position=[0.5, float("nan")]))
    episode = pq.read_table(src / name, columns=["episode_id"]).column(0)[0].as_py()
    line = one_line_error(invoke("convert", src, "--format", "d-inbc", "--out", tmp_path / "c"), episode)
    assert "pose1_position" in line and "not finite" in line and "vimagen generate" in line
    assert not (tmp_path / "c").exists()
    assert any("pose1_position" in p and "not a finite number" in p for p in validate(src)), validate(src)


def test_export_vima_refuses_an_incomplete_source(source, copy, tmp_path):
    src = copy(source)
    make_incomplete(src)
    one_line_error(invoke("export", src, "--format", "vima", "--out", tmp_path / "v"), "incomplete")
    assert not (tmp_path / "v").exists()
    result = invoke("export", src, "--format", "vima", "--out", tmp_path / "v", "--allow-partial")
    assert result.exit_code == 0, result.output


# ------------------------------------------------------------ 2: never delete what vimagen did not write
@pytest.mark.parametrize("names", [("README.md", "meta.json", "mine.parquet"), ("notes.txt",), ("sub/",)])
def test_overwrite_refuses_a_directory_vimagen_did_not_make(tmp_path, names):
    out = tmp_path / "users"
    out.mkdir()
    for name in names:
        if name.endswith("/"):
            (out / name).mkdir()
        else:
            (out / name).write_text("the user's own")
    before = snapshot(out)
    line = one_line_error(invoke(*GENERATE, "--out", out, "--overwrite"), "not a vimagen dataset")
    assert sorted(names)[0].rstrip("/") in line
    assert snapshot(out) == before and sorted(p.name for p in out.iterdir()) == sorted(n.rstrip("/") for n in names)


@pytest.mark.parametrize("foreign", ["foreign.parquet", "notes.txt", "rotate-train-00099.parquet"])
def test_resume_of_a_finished_dataset_refuses_a_foreign_file(source, copy, foreign):
    out = copy(source)
    (out / foreign).write_bytes(b"someone else's")
    before = snapshot(out)
    line = one_line_error(invoke(*GENERATE, "--out", out), foreign)
    assert "vimagen did not write" in line and snapshot(out) == before


def test_overwrite_of_our_dataset_with_a_foreign_file_is_refused(source, copy):
    out = copy(source)
    (out / "notes.txt").write_text("mine")
    before = snapshot(out)
    other = ["generate", "--tasks", "rotate", "--n", "1", "--workers", "1", "--out", out, "--overwrite"]
    one_line_error(invoke(*other), "notes.txt")
    assert snapshot(out) == before
    (out / "notes.txt").unlink()
    assert invoke(*other).exit_code == 0
    assert sorted(shards(out)) == ["rotate-train-00000.parquet"]


def test_leftovers_of_a_run_killed_before_its_first_manifest_are_cleaned(tmp_path):
    out = tmp_path / "early"
    out.mkdir()
    (out / ".manifest.json.tmp-4242").write_text("{")
    result = invoke("generate", "--tasks", "rotate", "--n", "1", "--workers", "1", "--out", out)
    assert result.exit_code == 0, result.output
    assert not list(out.glob(".*.tmp-*")) and validate(out) == []


def test_resuming_a_finished_dataset_writes_nothing(tmp_path):
    out = tmp_path / "finished"
    assert invoke(*GENERATE, "--out", out).exit_code == 0
    stamps = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
    result = invoke(*GENERATE, "--out", out)
    assert result.exit_code == 0 and "nothing to do" in result.output, result.output
    assert {p.name: p.stat().st_mtime_ns for p in out.iterdir()} == stamps


# -------------------------------------------------------------- 3: a re-run says what differs, or resumes
def test_rerun_after_the_source_is_finished_resumes_to_the_clean_conversion(source, conversion, copy, tmp_path):
    src = copy(source)
    make_incomplete(src)
    out = tmp_path / "c"
    assert invoke("convert", src, "--format", "d-inbc", "--out", out, "--allow-partial").exit_code == 0
    one_line_error(invoke("convert", src, "--format", "d-inbc", "--out", out), "incomplete")
    assert invoke(*GENERATE, "--out", src).exit_code == 0  # the generation is finished
    result = invoke("convert", src, "--format", "d-inbc", "--out", out)
    assert result.exit_code == 0, result.output
    assert shards(out) == shards(conversion)
    meta = json.loads((out / "meta.json").read_text())
    assert not meta["allow_partial"] and meta["missing"] == [] and validate_converted(out) == []


def test_refusals_name_what_differs(source, conversion, copy, tmp_path):
    out = copy(conversion)
    before = snapshot(out)
    line = one_line_error(invoke("convert", source, "--format", "d-inbc", "--answer", "single", "--out", out),
                          "other options")
    assert "answer: multi -> single" in line
    other = tmp_path / "other"
    assert invoke("generate", "--tasks", "rotate", "--n", "1", "--workers", "1", "--out", other).exit_code == 0
    line = one_line_error(invoke("convert", other, "--format", "d-inbc", "--out", out), "another dataset")
    assert str(other) in line and str(source) in line
    assert snapshot(out) == before


# ---------------------------------------------------------- 4: a resume checks size and hash of what it keeps
@pytest.mark.parametrize("damage", ["flip", "truncate"])
def test_generate_resume_regenerates_a_damaged_shard(source, copy, damage):
    out = copy(source)
    name = sorted(shards(out))[1]
    if damage == "flip":
        flip_a_byte(out / name)
    else:
        (out / name).write_bytes((out / name).read_bytes()[:1000])
    assert any(name in p for p in validate(out))
    result = invoke(*GENERATE, "--out", out)
    assert result.exit_code == 0 and "nothing to do" not in result.output, result.output
    assert shards(out) == shards(source) and validate(out) == []


@pytest.mark.parametrize("damage", ["flip", "truncate", "delete"])
def test_convert_resume_reconverts_a_damaged_output_shard(source, conversion, copy, damage):
    out = copy(conversion)
    name = sorted(shards(out))[0]
    if damage == "flip":
        flip_a_byte(out / name, 100)
    elif damage == "truncate":
        (out / name).write_bytes((out / name).read_bytes()[:500])
    else:
        (out / name).unlink()
    assert validate_converted(out) != []
    result = invoke("convert", source, "--format", "d-inbc", "--out", out)
    assert result.exit_code == 0, result.output
    assert shards(out) == shards(conversion) and validate_converted(out) == []


# ------------------------------------------------------ 5: what a killed conversion leaves is cleaned, reported
def test_killed_conversion_leftovers_are_reported_then_cleaned(source, conversion, copy):
    out = copy(conversion)
    name = sorted(shards(out))[0]
    (out / f".{name}.tmp-999999").write_bytes(b"PAR1")
    (out / ".meta.json.tmp-999999").write_text("{")
    (out / ".llara.tmp-999999" / "ep").mkdir(parents=True)
    problems = validate_converted(out)
    for leftover in (f".{name}.tmp-999999", ".meta.json.tmp-999999", ".llara.tmp-999999"):
        assert any(p.startswith(f"{leftover}: temporary") for p in problems), (leftover, problems)
    result = invoke("validate", out)
    assert result.exit_code == 1 and "temporary directory left by an interrupted run" in result.output
    assert invoke("convert", source, "--format", "d-inbc", "--out", out).exit_code == 0
    assert not [p for p in out.iterdir() if ".tmp-" in p.name] and validate_converted(out) == []
    data = [k for k in snapshot(conversion) if k not in ("meta.json", "README.md")]  # these name the directory
    assert {k: snapshot(out)[k] for k in data} == {k: snapshot(conversion)[k] for k in data}


def test_export_removes_what_a_killed_export_left(conversion, tmp_path):
    stale = tmp_path / ".ex.tmp-999999"
    (stale / "ep").mkdir(parents=True)
    result = invoke("export", conversion, "--format", "llara", "--out", tmp_path / "ex")
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ex"]


# ------------------------------------------------------------------ 6: validate catches every corruption
def edit_json(path, change) -> None:
    data = json.loads(path.read_text())
    change(data)
    path.write_text(json.dumps(data))


def first_unit(m: dict) -> dict:
    return m["units"][sorted(m["units"])[0]]


GENERATION_CORRUPTIONS = {
    "meta per-task count": (lambda d: edit_json(d / "meta.json", lambda m: m["tasks"]["rotate"].update(episodes=9)),
                            "meta.json: tasks.rotate.episodes is 9, manifest.json gives 2"),
    "meta shard list": (lambda d: edit_json(d / "meta.json", lambda m: m["shards"].pop()),
                        "meta.json: shards is"),
    "meta config": (lambda d: edit_json(d / "meta.json", lambda m: m["config"].update(seed=7)),
                    "meta.json: config.seed is 7, manifest.json gives 0"),
    "meta garbage": (lambda d: (d / "meta.json").write_text("{not json"), "meta.json: not JSON"),
    "meta emptied": (lambda d: (d / "meta.json").write_text("{}"), "meta.json: kind None is neither"),
    "meta deleted": (lambda d: (d / "meta.json").unlink(), "meta.json is missing"),
    "card deleted": (lambda d: (d / "README.md").unlink(), "README.md: the dataset card is missing"),
    "kind edited": (lambda d: edit_json(d / "meta.json", lambda m: m.update(kind="frames")),
                    "meta.json: kind 'frames' is neither"),
    "kind edited to conversations": (lambda d: edit_json(d / "meta.json", lambda m: m.update(kind="conversations")),
                                     "kind 'conversations' was edited: the directory holds a generated dataset"),
    "seeds_tried": (lambda d: edit_json(d / "manifest.json", lambda m: first_unit(m).update(seeds_tried=5)),
                    "says 5 seeds tried"),
    "failures": (lambda d: edit_json(d / "manifest.json", lambda m: first_unit(m)["failures"].append(
        {"seed": first_unit(m)["first_seed"] + 1, "reason": "edited"})), "seeds tried, but the shard's"),
    "failure seed": (lambda d: edit_json(d / "manifest.json", lambda m: (
        first_unit(m).update(seeds_tried=first_unit(m)["seeds_tried"] + 1),
        first_unit(m)["failures"].append({"seed": 4242, "reason": "edited"}))),
        "do not cover the seeds"),
    "first_seed": (lambda d: edit_json(d / "manifest.json", lambda m: first_unit(m).update(first_seed=3)),
                   "manifest.json records first_seed 3"),
    "episodes": (lambda d: edit_json(d / "manifest.json", lambda m: first_unit(m).update(episodes=2)),
                 "manifest.json says 2"),
    "actions": (lambda d: edit_json(d / "manifest.json", lambda m: first_unit(m).update(actions=99)),
                "manifest.json says 99"),
    "same-size bit flip": (lambda d: flip_a_byte(d / "rotate-train-00000.parquet"), "its SHA-256 is not the one"),
    "foreign file": (lambda d: (d / "notes.txt").write_text("x"), "notes.txt: not written by vimagen"),
    "generator_version edited, hashes fixed up": (lambda d: rewrite_shard(
        d, "rotate-train-00000.parquet", lambda rows: rows[0].update(generator_version="vimagen-9.9")),
        "generator_version 'vimagen-9.9' is not the"),
    "complete false on a finished dataset": (lambda d: edit_json(d / "manifest.json", lambda m: m.update(
        complete=False)), 'says "complete": false but lists 4 of 4'),
    "shard replaced by a symlink to identical bytes": (lambda d: symlink_shard(d, "rotate-train-00000.parquet"),
                                                       "rotate-train-00000.parquet: a symbolic link"),
}
FIXES = {  # the fix the problem line names, for the corruptions that hashes alone cannot see
    "generator_version edited, hashes fixed up": "remove the shard and run the generate command again",
    "complete false on a finished dataset": "again to rewrite it",
    "shard replaced by a symlink to identical bytes": "replace it by a copy of the file it points to",
    "llara json edited": "remove llara/ and run the same `vimagen convert --export llara` again",
    "foreign file in llara": "move it out",
    "foreign image in internvl": "move it out",
    "foreign file at the root": "move it out of the conversion",
    "card deleted": "again to rewrite it",
    "source_sha256 edited": "run the same `vimagen convert` again",
    "inputs edited": "run the same `vimagen convert` again",
}


def symlink_shard(d, name: str) -> None:
    target = d.parent / f"kept-{name}"
    shutil.copy(d / name, target)
    (d / name).unlink()
    (d / name).symlink_to(target)


@pytest.mark.parametrize("corruption", sorted(GENERATION_CORRUPTIONS))
def test_validate_catches_each_corruption_of_a_generation(source, copy, corruption):
    out = copy(source)
    plant, message = GENERATION_CORRUPTIONS[corruption]
    plant(out)
    problems = validate(out)
    assert any(message in p for p in problems), (message, problems)
    line = next(p for p in problems if message in p)
    assert "\n" not in line and FIXES.get(corruption, "") in line, line
    result = invoke("validate", out)
    assert result.exit_code == 1 and "Traceback" not in result.output, result.output


def swap_two_front_images(rows) -> None:
    """The first episode's two front views exchanged: every image stays a valid PNG of the right size."""
    obs = rows[0]["observations"]
    obs[0]["rgb_front"], obs[1]["rgb_front"] = obs[1]["rgb_front"], obs[0]["rgb_front"]


def test_validate_replay_catches_a_swapped_image_whose_hashes_were_fixed_up(source, copy):
    out = copy(source)
    name = "rotate-train-00000.parquet"
    rewrite_shard(out, name, swap_two_front_images)
    assert not [p for p in validate(out) if name in p]  # every check of its own passes: only a replay sees it
    problems = validate(out, replay=1)  # the first shard of the spread
    assert len(problems) == 1 and name in problems[0] and "replay of their seeds" in problems[0], problems
    assert "delete it and run `vimagen generate" in problems[0]
    result = invoke("validate", out, "--replay", 100)
    assert result.exit_code == 1 and "Traceback" not in result.output, result.output
    (out / name).unlink()  # the fix it names: delete the shard, and the generate command's resume regenerates it
    command = shlex.split(problems[0].split("`")[1])[1:]
    assert invoke(*command, "--out", out, "--workers", 1).exit_code == 0
    assert validate(out, replay=100) == [] and shards(out) == shards(source)


def test_validate_replay_of_a_sound_dataset_and_a_bad_count(source):
    assert validate(source, replay=100) == []
    one_line_error(invoke("validate", source, "--replay", -1), "--replay must be >= 0")


def delete_first_image(d) -> None:
    entry = json.loads((d / "llara" / "d-inbc.json").read_text())[0]
    (d / "llara" / entry["image"][0]).unlink()


CONVERSION_CORRUPTIONS = {
    "llara json deleted": (lambda d: (d / "llara" / "d-inbc.json").unlink(), "llara/d-inbc.json: missing"),
    "llara image deleted": (delete_first_image, "image files named in d-inbc.json are missing"),
    "internvl listing deleted": (lambda d: next((d / "internvl").glob("*.jsonl")).unlink(), "is missing"),
    "internvl images deleted": (lambda d: shutil.rmtree(d / "internvl" / "images"), "image files named in"),
    "foreign parquet": (lambda d: shutil.copy(d / "rotate-train-00000.parquet", d / "extra.parquet"),
                        "extra.parquet: not one of the conversion's shards"),
    "shard bit flip": (lambda d: flip_a_byte(d / "rotate-train-00000.parquet", 100), "its SHA-256 is not the one"),
    "shard deleted": (lambda d: (d / "rotate-train-00000.parquet").unlink(), "named in meta.json is missing"),
    "sample count": (lambda d: edit_json(d / "meta.json", lambda m: m.update(samples=1)), "counts samples 1"),
    "set counts": (lambda d: edit_json(d / "meta.json", lambda m: m["sets"].update({"d-inbc": 3})), "counts sets"),
    "shard list": (lambda d: edit_json(d / "meta.json", lambda m: m.pop("shards")), "meta.json lists no shards"),
    "kind edited": (lambda d: edit_json(d / "meta.json", lambda m: m.update(kind="episodes")),
                    "kind 'episodes' was edited: the directory holds a conversion"),
    "meta garbage": (lambda d: (d / "meta.json").write_text("[1, 2"), "meta.json: not JSON"),
    "llara json edited": (lambda d: edit_llara_answer(d), "sample rotate-train-0000000_0 is not the conversion's"),
    "foreign file in llara": (lambda d: (d / "llara" / "notes.txt").write_text("x"),
                              "llara: notes.txt is not part of the export"),
    "foreign image in internvl": (lambda d: (d / "internvl" / "images" / "x.png").write_bytes(b"x"),
                                  "internvl: images/x.png is not part of the export"),
    "foreign file at the root": (lambda d: (d / "notes.txt").write_text("x"),
                                 "notes.txt: not written by vimagen convert"),
    "card deleted": (lambda d: (d / "README.md").unlink(), "README.md: the dataset card is missing"),
    "source_sha256 edited": (lambda d: edit_json(d / "meta.json", lambda m: m["outputs"][
        "rotate-train-00000.parquet"].update(source_sha256="0" * 64)), "another SHA-256 than its inputs"),
    "inputs edited": (lambda d: edit_json(d / "meta.json", lambda m: m["inputs"].update(
        {"rotate-train-00000.parquet": "0" * 64})), "another SHA-256 than its inputs"),
}


def edit_llara_answer(d) -> None:
    edit_json(d / "llara" / "d-inbc.json", lambda entries: entries[0]["conversations"][1].update(
        value="Step 1: Pick up the object at <b>(0.100, 0.100)</b>, then place it at <b>(0.200, 0.200)</b>."))


@pytest.mark.parametrize("corruption", sorted(CONVERSION_CORRUPTIONS))
def test_validate_catches_each_corruption_of_a_conversion(conversion, copy, corruption):
    out = copy(conversion)
    plant, message = CONVERSION_CORRUPTIONS[corruption]
    plant(out)
    problems = validate(out)
    assert any(message in p for p in problems), (message, problems)
    line = next(p for p in problems if message in p)
    assert "\n" not in line and FIXES.get(corruption, "") in line, line
    result = invoke("validate", out)
    assert result.exit_code == 1 and "Traceback" not in result.output, result.output


def test_a_sound_generation_and_conversion_validate(source, conversion):
    assert validate(source) == [] and validate(conversion) == []
    assert load_manifest(source).complete and all(u.sha256 for u in load_manifest(source).units.values())
    assert pq.ParquetFile(next(conversion.glob("*.parquet"))).metadata.num_rows > 0


def test_merge_and_export_refuse_a_changed_shard(source, conversion, copy, tmp_path):
    part = copy(source, "part")
    flip_a_byte(part / "rotate-train-00000.parquet")
    line = one_line_error(invoke("merge", tmp_path / "merged", part), "rotate-train-00000.parquet")
    assert "SHA-256" in line and not (tmp_path / "merged").exists()

    conv = copy(conversion, "conv")
    flip_a_byte(conv / "rotate-train-00000.parquet", 100)
    line = one_line_error(invoke("export", conv, "--format", "llara", "--out", tmp_path / "ex"), "changed since")
    assert not (tmp_path / "ex").exists() and not list(tmp_path.glob(".ex.tmp-*"))


def test_a_foreign_parquet_in_a_finished_source_is_not_converted(source, conversion, copy, tmp_path):
    src = copy(source)
    (src / "notes.parquet").write_bytes(b"not an episode shard")
    (src / "meta.json").write_text("{garbage")  # the manifest is what convert trusts
    result = invoke("convert", src, "--format", "d-inbc", "--out", tmp_path / "c")
    assert result.exit_code == 0, result.output
    assert shards(tmp_path / "c") == shards(conversion)


@pytest.mark.parametrize("field, value", [("episodes", 7), ("seeds_tried", 5), ("actions", 0)])
def test_a_unit_record_edited_to_contradict_itself_is_refused_by_convert_and_regenerated_by_resume(
        field, value, source, copy, tmp_path):
    out = copy(source)
    edit_json(out / "manifest.json", lambda m: first_unit(m).update({field: value}))
    before = snapshot(out)
    line = one_line_error(invoke("convert", out, "--format", "inbc", "--out", tmp_path / "conv"),
                          "contradicts itself")
    assert "run `vimagen generate" in line and not (tmp_path / "conv").exists() and snapshot(out) == before
    command = shlex.split(line.split("`")[1])[1:]
    result = invoke(*command, "--out", out, "--workers", 1)  # the fix it names: the resume regenerates that shard
    assert result.exit_code == 0 and "oracle success 100.0%" in result.stdout, result.output
    assert shards(out) == shards(source) and validate(out) == []
