"""Issue 15, "Also: data safety": no command writes into its own input or over what it did not write.

`litevlp-train train` obeys the rules of `vimagen generate` and `convert`: its --out may not be its --model, a
--data conversion or the dataset that was converted (nor lie inside one or hold one), nor hold files it did not
write; a finished run given other options is refused naming what differs, and given the same ones is left as it
is. `vimagen convert`, `export` and `merge` refuse an output inside their input. Each refusal is one stderr line,
a non-zero exit, and the directories as they were.
"""
from __future__ import annotations

import os
from pathlib import Path

import pytest
from typer.testing import CliRunner

from vimagen.cli import app as vimagen_app

runner = CliRunner()


def one_line(result, code: int, *words: str) -> str:
    assert result.exit_code == code, (result.exit_code, result.output)
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in result.output, result.stderr
    for word in words:
        assert word in lines[0], (word, lines[0])
    return lines[0]


def listing(path: Path) -> dict[str, tuple[int, int]]:
    """Every file under `path` with its size and mtime: to show a directory was left as it was."""
    return {str(p.relative_to(path)): (p.stat().st_size, p.stat().st_mtime_ns)
            for p in sorted(path.rglob("*")) if p.is_file()}


def vimagen(*args):
    return runner.invoke(vimagen_app, [str(a) for a in args])


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("safety") / "ds"
    assert vimagen("generate", "--tasks", "rotate,follow_order", "--n", 2, "--workers", 1, "--out", out).exit_code == 0
    return out


@pytest.fixture(scope="module")
def conversion(dataset) -> Path:
    out = dataset.parent / "conv-m"
    assert vimagen("convert", dataset, "--format", "litevlp-m", "--workers", 1, "--out", out).exit_code == 0
    return out


def test_convert_into_its_own_input_is_refused(dataset):
    before = listing(dataset)
    one_line(vimagen("convert", dataset, "--format", "d-inbc", "--out", dataset / "sub"), 2, "inside its own input")
    one_line(vimagen("convert", dataset, "--format", "d-inbc", "--out", dataset), 2, "inside its own input")
    one_line(vimagen("convert", dataset, "--format", "d-inbc", "--out", dataset.parent), 2, "holds the input")
    assert listing(dataset) == before and not (dataset / "sub").exists()


def test_export_into_its_own_input_is_refused(dataset, conversion):
    before, conv_before = listing(dataset), listing(conversion)
    one_line(vimagen("export", dataset, "--format", "vima", "--out", dataset / "v"), 2, "inside its own input")
    one_line(vimagen("export", conversion, "--format", "llara", "--out", conversion / "l2"), 2,
             "inside its own input")
    assert listing(dataset) == before and listing(conversion) == conv_before


def test_merge_into_its_own_input_is_refused(dataset, tmp_path):
    before = listing(dataset)
    one_line(vimagen("merge", dataset / "merged", dataset), 2, "inside its own input")
    assert listing(dataset) == before and not (dataset / "merged").exists()


def test_an_output_through_a_symlink_loop_is_one_line(tmp_path):
    (tmp_path / "loop").symlink_to(tmp_path / "loop")
    one_line(vimagen("generate", "--tasks", "rotate", "--n", 1, "--out", tmp_path / "loop" / "a"), 2,
             "cannot follow its symlinks")


# ------------------------------------------------------------------------------------------------ the trainer
torch = pytest.importorskip("torch")
pytest.importorskip("transformers")


@pytest.fixture(scope="module")
def tiny(conversion, tmp_path_factory) -> Path:
    from litevlp_train.tiny import make_tiny

    return make_tiny(tmp_path_factory.mktemp("tiny") / "model", data=conversion, image_size=56)


def train(*args, data=None, model=None, out=None):
    from litevlp_train.cli import app

    argv = ["train", "--data", str(data), "--model", str(model), "--out", str(out), "--max_samples", "2",
            "--max_steps", "1", "--per_device_train_batch_size", "2", "--save_steps", "1", "--use_cpu", "True",
            "--report_to", "none", *map(str, args)]
    return runner.invoke(app, argv)


@pytest.mark.parametrize("where", ["model", "data", "inside data", "source dataset", "holds the model"])
def test_train_refuses_its_own_inputs(where, tiny, conversion, dataset):
    out = {"model": tiny, "data": conversion, "inside data": conversion / "ckpt", "source dataset": dataset,
           "holds the model": tiny.parent}[where]
    before = {p: listing(p) for p in (tiny, conversion, dataset)}
    one_line(train(data=conversion, model=tiny, out=out), 2, "--out")
    assert {p: listing(p) for p in before} == before
    assert not (conversion / "ckpt").exists()


@pytest.mark.parametrize("name", ["config.json", "notes.txt"])
def test_train_refuses_an_out_holding_files_it_did_not_write(name, tiny, conversion, tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / name).write_text("{\"mine\": true}\n")
    one_line(train(data=conversion, model=tiny, out=out), 2, name, "did not write")
    assert sorted(p.name for p in out.iterdir()) == [name] and (out / name).read_text() == "{\"mine\": true}\n"


def test_a_finished_run_is_kept_and_other_options_are_refused(tiny, conversion, tmp_path):
    out = tmp_path / "run"
    first = train(data=conversion, model=tiny, out=out)
    assert first.exit_code == 0, first.output
    assert (out / "model.safetensors").exists() and (out / "litevlp_run.json").exists()
    before = listing(out)
    other = train("--moc-scope", "observations", data=conversion, model=tiny, out=out)
    line = one_line(other, 2, "other options", "moc_scope")
    assert "observations" in line
    fitted = train("--time_budget_minutes", "60", "--fit_schedule_to_budget", "True", data=conversion, model=tiny,
                   out=out)  # the fitted schedule decides the weights: a run made without it is another run
    one_line(fitted, 2, "other options", "fit_schedule_to_budget")
    grouped = train("--train_sampling_strategy", "group_by_length", data=conversion, model=tiny, out=out)
    one_line(grouped, 2, "other options", "train_sampling_strategy")  # the training order decides the weights too
    again = train(data=conversion, model=tiny, out=out)
    assert again.exit_code == 0 and "nothing to do" in again.output, again.output
    assert listing(out) == before  # neither run touched the finished model


def test_an_interrupted_run_resumes_with_its_own_files(tiny, conversion, tmp_path):
    """What a run leaves before its final model (checkpoints, the record) is the trainer's own: resume accepts it."""
    out = tmp_path / "resume"
    assert train(data=conversion, model=tiny, out=out).exit_code == 0
    import json

    record = json.loads((out / "litevlp_run.json").read_text())
    (out / "litevlp_run.json").write_text(json.dumps({**record, "complete": False}))  # as if killed at the end
    os.remove(out / "model.safetensors")
    again = train(data=conversion, model=tiny, out=out)
    assert again.exit_code == 0, again.output
    assert (out / "model.safetensors").exists()
    assert json.loads((out / "litevlp_run.json").read_text())["complete"] is True


def test_a_resumed_run_ends_with_the_weights_of_the_run_uninterrupted(tiny, conversion, tmp_path):
    """Training is deterministic and resuming is exact: a run stopped at a checkpoint and started again with the
    same command ends with the same weights, bit for bit, as the run that was never stopped (so a long run cut by
    a session, or continued from its last checkpoint, is the same run)."""
    import json
    import shutil

    from safetensors.torch import load_file

    # 3 steps an epoch (6 samples, 2 a step): checkpoint-4 stops it inside the second epoch's shuffled order
    args = ("--max_samples", "6", "--max_steps", "6", "--save_steps", "2", "--save_total_limit", "3",
            "--learning_rate", "1e-2", "--seed", "3")
    whole, cut = tmp_path / "whole", tmp_path / "cut"
    assert train(*args, data=conversion, model=tiny, out=whole).exit_code == 0
    cut.mkdir()
    shutil.copytree(whole / "checkpoint-4", cut / "checkpoint-4")  # as if stopped after step 4
    record = json.loads((whole / "litevlp_run.json").read_text())
    (cut / "litevlp_run.json").write_text(json.dumps({**record, "complete": False}))
    again = train(*args, data=conversion, model=tiny, out=cut)
    assert again.exit_code == 0, again.output
    a, b = load_file(whole / "model.safetensors"), load_file(cut / "model.safetensors")
    assert a.keys() == b.keys()
    assert all(torch.equal(a[k], b[k]) for k in a)
    start = load_file(whole / "checkpoint-4" / "model.safetensors")
    assert any(not torch.equal(start[k], a[k]) for k in a)  # steps 5-6 trained: the test compares trained weights


@pytest.mark.parametrize("args, words", [
    (["--max_steps", "abc"], "invalid int value: 'abc'"),
    (["--learning_rate", "abc"], "invalid float value: 'abc'"),
    (["--max_steps", "0"], "--max_steps must be at least 1"),
    (["--moc_eps", "-1"], "--moc_eps must be >= 0"),
    (["--moc-eps", "-1"], "--moc_eps must be >= 0"),  # the dashed spelling of the earlier options still parses
    (["--max_tiles", "0"], "--max_tiles must be at least 1"),
    (["--lora_r", "-1"], "--lora_r must be >= 0"),
    (["--eval_every", "-1"], "--eval_every must be >= 0"),
    (["--moc_scope", "goals"], "--moc_scope must be all or observations"),
    (["--bogus", "1"], "unknown option(s) --bogus 1"),
])
def test_train_bad_values_are_one_line_and_write_nothing(args, words, tiny, conversion, tmp_path):
    out = tmp_path / "o"
    one_line(train(*args, data=conversion, model=tiny, out=out), 2, words)
    assert not out.exists()


def test_train_model_that_is_not_a_whole_checkpoint_is_one_line(conversion, tmp_path):
    half = tmp_path / "half"
    half.mkdir()
    (half / "config.json").write_text('{"model_type": "internvl"}')
    one_line(train(data=conversion, model=half, out=tmp_path / "o"), 2, "no weights")
    (half / "config.json").write_text('{"model_type": "internvl"')
    one_line(train(data=conversion, model=half, out=tmp_path / "o"), 2, "config.json is not a JSON object")
    (tmp_path / "afile").write_text("x")
    one_line(train(data=conversion, model=tmp_path / "afile", out=tmp_path / "o"), 2, "config.json not found")
    one_line(train(data=tmp_path / "afile", model=half, out=tmp_path / "o"), 2, "meta.json not found")
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("args, words", [
    (["make-tiny", "{file}"], "is a file"),
    (["make-tiny", "{new}", "--image-size", "0"], "positive multiple of 28"),
    (["make-tiny", "{new}", "--image-size", "-28"], "positive multiple of 28"),
    (["convert-internvl2", "{file}", "{new}"], "config.json not found"),
    (["moc-stats", "--data", "{file}", "--limit", "0"], "--limit must be at least 1"),
    (["moc-stats", "--data", "{file}", "--limit", "-1"], "--limit must be at least 1"),
    (["moc-stats", "--data", "{file}", "--max-tiles", "0"], "--max-tiles must be at least 1"),
    (["moc-stats", "--data", "{file}", "--image-size", "0"], "positive multiple of 28"),
])
def test_trainer_tools_bad_input_is_one_line(args, words, tmp_path):
    from litevlp_train.cli import app

    (tmp_path / "afile").write_text("x")
    argv = [a.format(file=tmp_path / "afile", new=tmp_path / "new") for a in args]
    one_line(runner.invoke(app, argv), 2, words)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]


def test_trainer_help_is_plain():
    from litevlp_train.cli import app

    text = runner.invoke(app, ["train", "--help"]).output
    assert "╭" not in text and "<bool>" not in text and "--moc_scope" in text and "--out" in text
    assert "TrainingArguments" in text and "--learning_rate 2e-05" in text  # the recipe's defaults, read from them


def test_disk_full_in_make_tiny_is_one_line_and_leaves_nothing(disk_full, tmp_path, monkeypatch):
    import litevlp_train.tiny
    from litevlp_train.cli import app

    monkeypatch.setattr(litevlp_train.tiny, "save_processor", disk_full)  # after the weights, before the rename
    one_line(runner.invoke(app, ["make-tiny", str(tmp_path / "m"), "--image-size", "56"]), 1, "no space left")
    assert list(tmp_path.iterdir()) == []  # neither the model nor its hidden temporary directory


def test_disk_full_while_training_is_one_line_and_the_run_resumes(disk_full, tiny, conversion, tmp_path,
                                                                   monkeypatch):
    from litevlp_train.train import LiteVLPTrainer

    save_model = LiteVLPTrainer.save_model

    def full_after_the_final_weights(self, output_dir=None, *args, **kwargs):
        save_model(self, output_dir, *args, **kwargs)
        if ".final.tmp-" in str(output_dir):  # the final model's staging, not a checkpoint
            disk_full()

    out = tmp_path / "full"
    with monkeypatch.context() as m:
        m.setattr(LiteVLPTrainer, "save_model", full_after_the_final_weights)
        result = train(data=conversion, model=tiny, out=out)
    # a run that got as far as training has printed the libraries' progress bars before it; the error is one line
    errors = [ln for ln in result.stderr.splitlines() if ln.startswith("error:")]
    assert result.exit_code == 1 and "Traceback" not in result.output, result.output
    assert len(errors) == 1 and "no space left" in errors[0] and result.stderr.rstrip().endswith(errors[0])
    assert not (out / "model.safetensors").exists() and not list(out.glob(".final.tmp*"))  # the staging is gone
    again = train(data=conversion, model=tiny, out=out)  # the same command once there is room
    assert again.exit_code == 0, again.output
    assert (out / "model.safetensors").exists()
