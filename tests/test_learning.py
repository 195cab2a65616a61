"""The learning loop's parts: make-model, evaluation during training, the time budget, set selection, eval
--first-seed and benchmarks/learn.py end to end on the tiny preset."""

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("transformers")
pytestmark = pytest.mark.usefixtures("one_thread")

from typer.testing import CliRunner

from converters.convert import ConvertOptions, convert_dataset
from litevlp_train.arguments import parse
from litevlp_train.callbacks import coordinate_mask
from litevlp_train.cli import app
from litevlp_train.data import ChatEncoder, DataError
from litevlp_train.train import train
from vimagen.cliutil import UsageError

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def d_inbc(small_dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("learn") / "d-inbc"
    convert_dataset(small_dataset, out, ConvertOptions("d-inbc"), workers=1)
    return out


@pytest.fixture(scope="module")
def model(d_inbc, tmp_path_factory):
    out = tmp_path_factory.mktemp("model") / "m"
    result = CliRunner().invoke(app, ["make-model", str(out), "--hidden", "32", "--layers", "1", "--heads", "2",
                                      "--image-size", "56", "--vocab-from", str(d_inbc)])
    assert result.exit_code == 0, result.output
    return out


def test_make_model_builds_the_size_asked_for(model, d_inbc):
    config = json.loads((model / "config.json").read_text())
    assert config["text_config"]["hidden_size"] == 32 and config["vision_config"]["hidden_size"] == 32
    assert config["text_config"]["num_hidden_layers"] == 1 and config["vision_config"]["num_hidden_layers"] == 1
    assert config["text_config"]["num_attention_heads"] == 2 and config["text_config"]["num_key_value_heads"] == 1
    assert config["vision_config"]["image_size"] == [56, 56] or config["vision_config"]["image_size"] == 56
    assert config["image_seq_length"] == 4
    enc = ChatEncoder.from_pretrained(model)
    tokens = enc.tokenizer.tokenize("at <b>(0.344, 0.500)</b>")
    assert [t for t in tokens if t.strip("Ġ").isdigit()] == list("0344" "0500")  # digit by digit
    # The tokenizer learned the set's phrases: a sample's boilerplate is a few tokens, not one per word.
    assert len(enc.tokenizer.tokenize("The image coordinate ranges from 0 to 1.")) < 8


def test_words_tokenizer_keeps_a_name_the_same_tokens_wherever_it_stands(d_inbc, tmp_path):
    out = tmp_path / "w"
    result = CliRunner().invoke(app, ["make-model", str(out), "--hidden", "32", "--layers", "1", "--heads", "2",
                                      "--image-size", "56", "--vocab-from", str(d_inbc), "--tokenizer", "words"])
    assert result.exit_code == 0, result.output
    tok = ChatEncoder.from_pretrained(out).tokenizer
    prompt = "Put the <p>red and green polka dot heart</p> at <b>(0.504, 0.594), {0.055, 0.180}</b> into the"
    answer = "Step 1: Pick up the <p>red and green polka dot heart</p> at <b>(0.848, 0.609)</b>, rotate <r>[-29]</r>"
    name = tok.encode("<p>red and green polka dot heart</p>", add_special_tokens=False)
    for text in (prompt, answer):
        ids = tok.encode(text, add_special_tokens=False)
        assert any(ids[i:i + len(name)] == name for i in range(len(ids))), text  # the same ids in both
        assert tok.decode(ids) == text  # lossless
    pieces = [tok.decode([i]) for i in name]
    assert pieces[0] == "<p>" and pieces[-1] == "</p>" and "".join(pieces) == "<p>red and green polka dot heart</p>"
    assert all(" " not in p.lstrip(" ") for p in pieces)  # no merge crosses a space
    from converters.templates import ACTION_FORMAT

    assert len(tok.encode(ACTION_FORMAT["suction"], add_special_tokens=False)) == 1
    bad = CliRunner().invoke(app, ["make-model", str(tmp_path / "x"), "--tokenizer", "chars"])
    assert bad.exit_code != 0 and "unknown --tokenizer 'chars'" in bad.output and not (tmp_path / "x").exists()


@pytest.mark.parametrize("argv, message", [
    (["--image-size", "50"], "multiple of 28"),
    (["--image-size", "0"], "multiple of 28"),
    (["--heads", "3", "--hidden", "48"], "--heads must be 1 or even"),
    (["--hidden", "30", "--heads", "4"], "multiple of 2 x --heads"),
    (["--layers", "0"], "--layers must be >= 1"),
    (["--preset", "huge"], "unknown --preset 'huge'"),
])
def test_make_model_refuses_bad_sizes_in_one_line(tmp_path, argv, message):
    result = CliRunner().invoke(app, ["make-model", str(tmp_path / "m"), *argv])
    assert result.exit_code == 2
    assert message in result.output and len(result.output.strip().splitlines()) == 1, result.output
    assert list(tmp_path.iterdir()) == []  # neither the model nor a temporary


def test_make_model_refuses_a_non_empty_output(tmp_path):
    (tmp_path / "m").mkdir()
    (tmp_path / "m" / "notes.txt").write_text("mine")
    result = CliRunner().invoke(app, ["make-model", str(tmp_path / "m")])
    assert result.exit_code == 2 and "not empty" in result.output
    assert (tmp_path / "m" / "notes.txt").read_text() == "mine" and len(list((tmp_path / "m").iterdir())) == 1


def test_coordinate_mask_marks_the_digits_of_points_only(model):
    enc = ChatEncoder.from_pretrained(model)
    answer = "Step 1: Pick up the <p>red block</p> at <b>(0.344, 0.500)</b>, rotate <r>[-20]</r> degrees."
    tokens = enc.tokenizer.tokenize(answer)
    marked = "".join(t for t, m in zip(tokens, coordinate_mask(tokens)) if m)
    assert marked == "344500"  # the decimals of the points: not "0.", not the step number, not the rotation
    words = ["Step", " ", "1", ":", " at", " ", "<b>", "(", "0", ".", "3", "4", "4", ",", " ", "0", ".", "5", "0", "0",
             ")", "</b>", ",", " ", "<r>", "[", "-", "2", "0", "]"]  # a words tokenizer: "<b>" and "(" apart
    assert "".join(t for t, m in zip(words, coordinate_mask(words)) if m) == "344500"


def test_training_logs_held_out_and_closed_loop_figures_and_stops_at_its_budget(model, d_inbc, tmp_path):
    out = tmp_path / "run"
    args = parse(["--model", str(model), "--data", str(d_inbc), "--output_dir", str(out), "--moc", "False",
                  "--freeze_vision", "False", "--max_steps", "4", "--per_device_train_batch_size", "2",
                  "--learning_rate", "1e-3", "--logging_steps", "2", "--save_steps", "100", "--use_cpu", "True",
                  "--eval_every", "2", "--eval_tasks", "rotate", "--eval_episodes", "1", "--held_out", str(d_inbc),
                  "--held_out_samples", "4", "--sets", "d-inbc"])
    train(*args)
    history = json.loads((out / "trainer_state.json").read_text())["log_history"]
    evals = [h for h in history if "eval_success" in h]
    assert [h["step"] for h in evals] == [2, 4]
    for h in evals:
        assert 0 <= h["eval_token_accuracy"] <= 1 and 0 <= h["eval_coord_accuracy"] <= 1
        assert h["eval_coord_loss"] > 0 and h["eval_episodes"] == 1
        assert 0 <= h["eval_success"] <= 1 and 0 <= h["eval_first_parse"] <= 1
        assert "eval_pick_spread" in h and "eval_success_rotate" in h

    budget = tmp_path / "budget"
    train(*parse(["--model", str(model), "--data", str(d_inbc), "--output_dir", str(budget), "--moc", "False",
                  "--max_steps", "50", "--per_device_train_batch_size", "2", "--save_steps", "100",
                  "--use_cpu", "True", "--time_budget_minutes", "0.00001"]))
    state = json.loads((budget / "trainer_state.json").read_text())
    assert state["global_step"] == 1  # stopped after its first step, and still wrote the final model
    assert (budget / "model.safetensors").exists()


def test_a_resumed_run_keeps_the_time_budget_it_was_given(model, d_inbc, tmp_path):
    """The time spent is saved with each checkpoint; a resume counts it, so stopping and resuming a 90-minute run
    does not give it a fresh 90 minutes (learn.py's budget would then mean nothing)."""
    from transformers import TrainerControl, TrainerState

    from litevlp_train.callbacks import TimeBudget

    out = tmp_path / "run"
    train(*parse(["--model", str(model), "--data", str(d_inbc), "--output_dir", str(out), "--moc", "False",
                  "--max_steps", "2", "--per_device_train_batch_size", "2", "--save_steps", "2",
                  "--use_cpu", "True", "--time_budget_minutes", "60"]))
    saved = json.loads((out / "checkpoint-2" / "trainer_state.json").read_text())["stateful_callbacks"]["TimeBudget"]
    assert saved["args"] == {"minutes": 60, "fit": False} and 0 < saved["attributes"]["spent"] < 600

    state = TrainerState.load_from_json(str(out / "checkpoint-2" / "trainer_state.json"))  # what a resume reads
    state.stateful_callbacks["TimeBudget"]["attributes"]["spent"] = 60 * 60 - 0.5  # half a second of budget left
    budget, control = TimeBudget(60), TrainerControl()
    budget.on_train_begin(None, state, control)
    budget.on_step_end(None, state, control)
    assert not control.should_training_stop and budget.elapsed() >= 60 * 60 - 0.5
    budget.t0 -= 1.0  # one more second of training
    budget.on_step_end(None, state, control)
    assert control.should_training_stop and control.should_save
    fresh = TimeBudget(60)  # a run that starts from nothing has its whole budget
    fresh.on_train_begin(None, TrainerState(stateful_callbacks=[TimeBudget(60)]), TrainerControl())
    assert fresh.elapsed() < 1.0


def test_a_budget_that_ends_before_max_steps_says_so_once(capsys):
    """At the step rate so far, a 10-minute budget at 2 s a step ends near step 300 of 1,000: one line says so (the
    cosine schedule would be cut at 30 %), and the stop says how much of the schedule ran. A budget that fits says
    nothing."""
    from transformers import TrainerControl, TrainerState

    from litevlp_train.callbacks import TimeBudget

    def run(max_steps: int) -> str:
        now = [0.0]  # the budget's clock: each step takes two seconds
        budget, control = TimeBudget(10), TrainerControl()
        budget.clock = lambda: now[0]
        state = TrainerState(max_steps=max_steps, global_step=0)
        budget.on_train_begin(None, state, control)
        for step in range(1, 400):
            state.global_step = step
            now[0] += 2.0
            budget.on_step_end(None, state, control)
            if control.should_training_stop:
                break
        return capsys.readouterr().out

    short = run(1000)
    assert short.count("budget ends at about step") == 1
    assert "at 2.00 s a step the 10-minute budget ends at about step 300 of --max_steps 1,000 (30 %" in short
    assert "10 minutes spent at step 300 of --max_steps 1,000 (30 % of the schedule)" in short
    assert run(250) == ""


def test_a_schedule_fitted_to_the_budget_decays_in_full_by_the_budget_s_end(capsys):
    """--fit_schedule_to_budget: a 10-minute budget at 2 s a step ends near step 300 of 1,000, so the cosine is made
    to end there and training stops at its end, with the learning rate decayed. The steps slow down to 3 s after step
    100 (as closed-loop checks slow a run): the projection made again each tenth of the budget moves the end in, and
    the run still stops inside the budget. A resume takes the saved end."""
    import torch
    from transformers import TrainerControl, TrainerState, get_cosine_schedule_with_warmup

    from litevlp_train.callbacks import TimeBudget, schedule_horizon

    def scheduler():
        optimizer = torch.optim.SGD([torch.nn.Parameter(torch.zeros(1))], lr=1.0)
        return get_cosine_schedule_with_warmup(optimizer, num_warmup_steps=30, num_training_steps=1000)

    now = [0.0]  # the budget's clock, in seconds: the steps' time, not the machine's
    budget, control, sched = TimeBudget(10, fit=True), TrainerControl(), scheduler()
    budget.clock = lambda: now[0]
    state = TrainerState(max_steps=1000, global_step=0)
    budget.on_train_begin(None, state, control, lr_scheduler=sched)
    horizons = []
    while not control.should_training_stop:
        state.global_step += 1
        sched.optimizer.step()
        sched.step()
        now[0] += 2.0 if state.global_step <= 100 else 3.0
        budget.on_step_end(None, state, control, lr_scheduler=sched)
        horizons.append(budget.horizon)
    out = capsys.readouterr().out
    assert horizons[13] is None and horizons[14] == 300  # the first projection: step 15, 5 % of the budget (30 s)
    # the end moved in (from 300); the budget (600 s, at step 234) stops the run a step before it
    assert 200 < state.global_step < budget.horizon <= state.global_step + 2 and budget.elapsed() <= 603
    assert sched.get_last_lr()[0] < 1e-3  # the schedule ran to its end: the learning rate decayed
    assert schedule_horizon(sched) == budget.horizon and len({h for h in horizons if h}) > 2
    assert "(30 % of the schedule); the learning-rate schedule now ends there (--fit_schedule_to_budget)" in out
    saved = budget.state()
    assert saved["args"]["fit"] and saved["attributes"]["horizon"] == budget.horizon

    resumed, fresh = TimeBudget(10, fit=True), scheduler()
    resumed.on_train_begin(None, TrainerState(stateful_callbacks={"TimeBudget": saved}), TrainerControl(),
                           lr_scheduler=fresh)
    assert schedule_horizon(fresh) == budget.horizon and resumed.spent == saved["attributes"]["spent"]
    # at the end of a fitted schedule training stops, and says so (a run resumed there with budget left)
    ending = TimeBudget(10, fit=True)
    at_end = TrainerState(max_steps=1000, global_step=budget.horizon, stateful_callbacks={"TimeBudget": {
        **saved, "attributes": {**saved["attributes"], "spent": 300.0}}})
    stop = TrainerControl()
    ending.on_train_begin(None, at_end, stop, lr_scheduler=scheduler())
    ending.on_step_end(None, at_end, stop, lr_scheduler=fresh)
    assert stop.should_training_stop and stop.should_save
    assert f"the schedule fitted to the budget ended at step {budget.horizon:,}" in capsys.readouterr().out
    unfitted = scheduler()
    TimeBudget(10).on_train_begin(None, TrainerState(stateful_callbacks={"TimeBudget": saved}), TrainerControl(),
                                  lr_scheduler=unfitted)
    assert schedule_horizon(unfitted) == 1000  # without --fit_schedule_to_budget the schedule is the one asked for


def test_a_trainer_run_fits_its_cosine_to_a_short_budget(model, d_inbc, tmp_path, monkeypatch):
    """The Trainer's own schedule is the one fitted: in a 3-second budget with room for far fewer than 100,000 steps,
    the run ends at the fitted end, recorded in its checkpoint, with a learning rate below the unfitted cosine's.
    The budget's clock is a fake one, 50 ms a reading (about one a step), so a loaded machine gives the same run."""
    import itertools
    import math

    from litevlp_train.callbacks import TimeBudget

    ticks = itertools.count()
    monkeypatch.setattr(TimeBudget, "clock", staticmethod(lambda: 0.05 * next(ticks)))
    out = tmp_path / "fitted"
    train(*parse(["--model", str(model), "--data", str(d_inbc), "--output_dir", str(out), "--moc", "False",
                  "--max_steps", "100000", "--per_device_train_batch_size", "2", "--save_steps", "100000",
                  "--logging_steps", "1", "--warmup_steps", "0", "--learning_rate", "1e-3", "--use_cpu", "True",
                  "--time_budget_minutes", str(3 / 60), "--fit_schedule_to_budget", "True"]))
    state = json.loads((out / "trainer_state.json").read_text())
    horizon = state["stateful_callbacks"]["TimeBudget"]["attributes"]["horizon"]
    step, lr = state["global_step"], [h["learning_rate"] for h in state["log_history"] if "learning_rate" in h][-1]
    assert 10 <= step <= horizon < 100_000
    assert lr < 0.9 * 1e-3 * 0.5 * (1 + math.cos(math.pi * step / 100_000))


@pytest.mark.parametrize("argv, why", [
    (["--fit_schedule_to_budget", "True"], "give both"),
    (["--fit_schedule_to_budget", "True", "--time_budget_minutes", "5", "--lr_scheduler_type", "constant"],
     "needs a schedule that decays to an end step"),
])
def test_fitting_the_schedule_needs_a_budget_and_a_schedule_with_an_end(argv, why, model, d_inbc, tmp_path):
    with pytest.raises(UsageError, match=why):
        parse(["--model", str(model), "--data", str(d_inbc), "--output_dir", str(tmp_path / "run"), *argv])


def test_unknown_set_and_bad_eval_options_are_refused(model, d_inbc, tmp_path):
    with pytest.raises(DataError, match="--sets obj_loc not in the data"):
        train(*parse(["--model", str(model), "--data", str(d_inbc), "--output_dir", str(tmp_path / "a"),
                      "--sets", "obj_loc", "--use_cpu", "True"]))
    for bad, message in ((["--eval_tasks", "rotate,no_such_task"], "unknown task 'no_such_task'"),
                         (["--eval_tasks", "rotate", "--eval_format", "llara"], "unknown format 'llara'")):
        with pytest.raises(ValueError, match=message):  # before the model loads, not at the first measurement
            train(*parse(["--model", str(model), "--data", str(d_inbc), "--output_dir", str(tmp_path / "a"),
                          "--eval_every", "1", "--use_cpu", "True", *bad]))
    with pytest.raises(UsageError, match="--eval_every must be >= 0"):
        parse(["--model", str(model), "--data", str(d_inbc), "--output_dir", str(tmp_path / "b"),
               "--eval_every", "-1"])
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def test_eval_first_seed_moves_the_seed_block(tmp_path):
    import pyarrow.parquet as pq

    from vimagen.cli import app as vimagen_app

    out = tmp_path / "eval"
    result = CliRunner().invoke(vimagen_app, ["eval", "--policy", "oracle", "--tasks", "rotate", "--partitions", "L1",
                                              "--episodes", "2", "--first-seed", "300000", "--workers", "1",
                                              "--out", str(out)])
    assert result.exit_code == 0, result.output
    seeds = sorted(r["seed"] for s in out.glob("*.parquet") for r in pq.read_table(s, columns=["seed"]).to_pylist())
    assert seeds == [300000, 300001]
    bad = CliRunner().invoke(vimagen_app, ["eval", "--policy", "oracle", "--first-seed", "-3", "--out",
                                           str(tmp_path / "bad")])
    assert bad.exit_code == 2 and "--first-seed must be between 0" in bad.output
    assert not (tmp_path / "bad").exists()


def in_process(argv: list[str], log) -> int:
    """A stage of benchmarks/learn.py run in this process, through the CLI app of its command (the loop's own runner
    starts a process per stage, each importing torch and transformers again); its output goes to the loop's log."""
    import traceback

    from vimagen.cli import app as vimagen_app

    result = CliRunner().invoke({"vimagen": vimagen_app, "litevlp-train": app}[argv[0]], argv[1:])
    log.write(result.output)
    if result.exception is not None and not isinstance(result.exception, SystemExit):
        log.write("".join(traceback.format_exception(*result.exc_info)))
    return result.exit_code


def commands(work: Path, prefix: str) -> list[str]:
    return [ln for ln in (work / "learn.log").read_text().splitlines() if ln.startswith("$ " + prefix)]


TINY_LOOP = ["--tasks", "rotate", "--episodes-per-task", "2", "--preset", "tiny", "--batch", "2", "--eval-every", "2",
             "--eval-episodes", "1", "--loop-episodes", "1", "--workers", "1"]


@pytest.fixture(scope="module")
def learn_loop(tmp_path_factory):
    """benchmarks/learn.py on the tiny preset, its stages in this process: D-inBC with its retry samples (the
    default) and aux-b's obj_loc. Returns the module, the work directory and the arguments."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    import learn

    work = tmp_path_factory.mktemp("loop") / "work"
    argv = ["--work", str(work), *TINY_LOOP, "--max-steps", "4", "--sets", "d-inbc,obj_loc"]
    learn.main(argv, runner=in_process)
    return learn, work, argv


def test_learn_benchmark_runs_the_whole_loop_on_the_tiny_preset(learn_loop, capsys):
    learn, work, argv = learn_loop
    report = (work / "report.md").read_text()
    assert "| rotate |" in report and "| **mean** |" in report and "| train |" in report
    clock = re.search(r"Training clock over every invocation .*: (\d+) s \((\d+\.\d) min of 112\)", report)
    assert clock and float(clock[2]) < 15, report[-400:]
    assert 0 < learn.trained_seconds(work / "run") < 900  # the final model's state holds the clock as training ended
    data = json.loads((work / "report.json").read_text())
    assert data["trained"]["rotate"]["n"] == 1 and [r["step"] for r in data["curve"]] == [2, 4]
    # Resumable: the same command again makes no model and trains nothing, and prints the same table.
    capsys.readouterr()
    learn.main(argv, runner=in_process)
    assert "| rotate |" in capsys.readouterr().out
    assert len(commands(work, "litevlp-train make-model")) == len(commands(work, "litevlp-train train")) == 1
    assert len(commands(work, "vimagen eval")) == 4  # each evaluation again, which finds nothing left to do


def test_learn_benchmark_retry_samples_train_on_their_set(learn_loop):
    """Retry samples (the default): D-inBC is converted with its retry samples, and the trainer is told their set."""
    _, work, _ = learn_loop
    meta = json.loads((work / "d-inbc-retry" / "meta.json").read_text())
    assert meta["options"]["retries"] is True and meta["sets"] == {"d-inbc": 2, "d-inbc-retry": 2}
    train = commands(work, "litevlp-train train")[0]
    assert f"--data {work / 'd-inbc-retry'} --data {work / 'aux-b'}" in train
    assert "--sets d-inbc obj_loc d-inbc-retry --freeze_vision" in train
    assert "retry samples" in (work / "report.md").read_text()


def test_learn_benchmark_mix_trains_on_llara_s_one_to_one_mix(learn_loop, tmp_path):
    """--mix: aux-b converted with --mix (D-inBC plus each auxiliary set capped at its count) is the only training
    data, so D-inBC is not counted twice and no separate d-inbc conversion is made."""
    import shutil

    import pyarrow.parquet as pq

    learn, loop_work, _ = learn_loop
    work = tmp_path / "work"
    for episodes in ("episodes", "held-out-episodes"):  # the same generation: `vimagen generate` finds it complete
        shutil.copytree(loop_work / episodes, work / episodes)
    learn.main(["--work", str(work), *TINY_LOOP, "--max-steps", "2", "--sets", "d-inbc,obj_loc", "--mix",
                "--group-by-length", "--no-retry-samples"], runner=in_process)
    assert not (work / "d-inbc").exists()
    sets = [s for f in sorted((work / "aux-b-mix").glob("*.parquet")) for s in pq.read_table(f)["set"].to_pylist()]
    assert sets.count("obj_loc") <= sets.count("d-inbc") == 2
    train = commands(work, "litevlp-train train")[0]
    assert f"--data {work / 'aux-b-mix'} --model" in train and "--train_sampling_strategy group_by_length" in train
    assert "(1:1 mix), grouped by length" in (work / "report.md").read_text()


def test_learn_benchmark_litevlp_m_trains_with_history_images_and_moc(learn_loop, tmp_path):
    """--format litevlp-m: the episodes converted to litevlp-m with retry samples of 1-2 misses, trained with MOC,
    and every closed loop (during training and after) asked in litevlp-m, which the checkpoint records."""
    learn, _, _ = learn_loop
    work = tmp_path / "work"
    learn.main(["--work", str(work), *TINY_LOOP, "--tasks", "follow_order", "--max-steps", "2", "--format",
                "litevlp-m", "--retry-misses", "2", "--retry-counts", "each", "--max-history", "1", "--answer",
                "single"], runner=in_process)
    meta = json.loads((work / "litevlp-m-retry" / "meta.json").read_text())
    assert meta["options"]["format"] == "litevlp-m" and meta["options"]["retry_misses"] == 2
    assert meta["options"]["max_history"] == 1 and meta["options"]["answer"] == "single"
    assert json.loads((work / "held-out" / "meta.json").read_text())["options"]["max_history"] == 1
    assert meta["sets"]["litevlp-m-retry"] == 2 * meta["sets"]["litevlp-m"] > 0
    train = commands(work, "litevlp-train train")[0]
    assert f"--data {work / 'litevlp-m-retry'} --data {work / 'aux-b'}" in train and " --moc " in train
    assert "--sets litevlp-m obj_loc litevlp-m-retry --freeze_vision" in train and "--eval_format litevlp-m" in train
    assert all("--format litevlp-m" in c for c in commands(work, "vimagen eval"))
    trained_on = json.loads((work / "run" / "config.json").read_text())["vimagen_trained_on"]
    assert trained_on["format"] == "litevlp-m" and trained_on["max_history"] == 1
    for evaluation in ("eval-untrained", "eval-trained"):  # the untrained model records nothing: told the layout
        config = json.loads((work / evaluation / "eval.json").read_text())["config"]
        assert config["format"] == "litevlp-m" and config["max_history"] == 1
    assert "MOC drop" in (work / "learn.log").read_text()
    assert (work / "report.md").read_text().startswith(
        "# Learning loop (litevlp-m, MOC on, history 1, single answers, tiny, 2 episodes")


def test_learn_benchmark_names_the_long_horizon_tasks_and_checks_options_before_running(learn_loop, tmp_path):
    """--tasks long-horizon stands for the seven L1 tasks of VIMA's long-horizon groups, listed in the report; options
    that do not go with the format are refused before any command runs."""
    learn, _, _ = learn_loop
    ran: list[list[str]] = []
    work = tmp_path / "plan"
    learn.main(["--work", str(work), "--tasks", "long-horizon", "--format", "litevlp-m", "--no-moc",
                "--image-cache-mb", "512", "--eval-partitions", "L1,L3", "--fit-schedule"],
               runner=lambda argv, log: ran.append(argv) or 0)
    seven = ("rearrange,rearrange_then_restore,follow_order,same_shape,manipulate_old_neighbor,"
             "pick_in_order_then_restore,sweep_without_exceeding")
    assert ran[0][:4] == ["vimagen", "generate", "--tasks", seven] and ran[0][5] == str(7 * 1000)
    train = " ".join(next(a for a in ran if a[1] == "train"))
    assert "--no-moc" in train and "--image_cache_mb 512.0" in train and "--fit_schedule_to_budget True" in train
    report = (work / "report.md").read_text()
    assert f"Tasks: long-horizon = {seven.replace(',', ', ')}." in report and "litevlp-m, MOC off" in report
    assert all(report.count(f"| {task} | 0.0 (n=0) |") == 2 for task in seven.split(","))  # a row per task, partition
    evals = [(a[a.index("--partitions") + 1], a[a.index("--policy") + 1], a[-1]) for a in ran if a[1] == "eval"]
    model, run = f"litevlp:{work / 'model'}", f"litevlp:{work / 'run'}"
    assert evals == [("L1", model, str(work / "eval-untrained")), ("L3", model, str(work / "eval-untrained-L3")),
                     ("L1", run, str(work / "eval-trained")), ("L3", run, str(work / "eval-trained-L3"))]
    assert "Closed loop: L1, 20 episodes" in report and "Closed loop: L3, 20 episodes" in report
    assert set(json.loads((work / "report.json").read_text())["partitions"]) == {"L1", "L3"}
    for argv, message in ((["--format", "litevlp-m", "--sets", "d-inbc,obj_loc"], "--sets must hold litevlp-m"),
                          (["--format", "litevlp-m", "--mix"], "does not go with --format litevlp-m"),
                          (["--retry-misses", "0"], "--retry-misses must be >= 1"),
                          (["--max-steps", "0"], "--max-steps must be >= 1 and --train-minutes > 0"),
                          (["--train-minutes", "0"], "--max-steps must be >= 1 and --train-minutes > 0"),
                          (["--max-history", "2"], "--max-history apply to --format litevlp-m only"),
                          (["--format", "litevlp-m", "--max-history", "-1"], "--max-history must be >= 0"),
                          (["--eval-partitions", "L1,L5"], "--eval-partitions must be a comma list of L1, L2"),
                          (["--eval-partitions", ","], "--eval-partitions must be a comma list of L1, L2")):
        with pytest.raises(SystemExit, match=message):
            learn.main(["--work", str(tmp_path / "refused"), *argv], runner=lambda argv, log: ran.append(argv) or 0)
    assert not (tmp_path / "refused").exists() and len(ran) == 11  # those of the first run only


@pytest.mark.parametrize("argv, grouped", [([], False), (["--format", "litevlp-m"], True),
                                           (["--format", "litevlp-m", "--no-group-by-length"], False),
                                           (["--group-by-length"], True)])
def test_learn_benchmark_groups_litevlp_m_batches_by_length_unless_told(learn_loop, tmp_path, argv, grouped):
    """litevlp-m trains on batches of like length by default (its requests are several times as long as the
    one-image obj_loc samples beside them); d-inbc on random batches. Each way can be asked for."""
    learn, _, _ = learn_loop
    ran: list[list[str]] = []
    work = tmp_path / "plan"
    learn.main(["--work", str(work), *argv], runner=lambda argv, log: ran.append(argv) or 0)
    train = " ".join(next(a for a in ran if a[1] == "train"))
    assert ("--train_sampling_strategy group_by_length" in train) is grouped
    assert (", grouped by length, " in (work / "report.md").read_text()) is grouped


def test_learn_benchmark_draws_one_miss_count_per_action_when_asked(learn_loop, tmp_path):
    """--retry-misses N --retry-counts one goes to the main conversion (one retry sample per action, its count
    drawn from 1 .. N) and into the report's header; the held-out conversion has no retry samples."""
    learn, _, _ = learn_loop
    ran: list[list[str]] = []
    work = tmp_path / "plan"
    learn.main(["--work", str(work), "--retry-misses", "4", "--retry-counts", "one"],
               runner=lambda argv, log: ran.append(argv) or 0)
    converts = [a for a in ran if a[1] == "convert"]
    assert converts[0] == ["vimagen", "convert", str(work / "episodes"), "--format", "d-inbc", "--out",
                           str(work / "d-inbc-retry"), "--workers", "2", "--retry-samples", "--retry-misses", "4",
                           "--retry-counts", "one"]
    assert all("--retry-counts" not in a for a in converts[1:])
    assert "retry samples (1-4 misses, one count drawn per action)" in (work / "report.md").read_text()


def test_learn_benchmark_trains_on_scene_loc_from_its_own_conversion(learn_loop, tmp_path):
    """--sets may name scene_loc (a box read from the observations' text): the loop converts it (format scene-loc)
    and trains on it; LLaRA's --mix does not hold it."""
    learn, _, _ = learn_loop
    ran: list[list[str]] = []
    work = tmp_path / "plan"
    learn.main(["--work", str(work), "--tasks", "long-horizon", "--format", "litevlp-m", "--sets",
                "litevlp-m,scene_loc"], runner=lambda argv, log: ran.append(argv) or 0)
    converts = [a for a in ran if a[1] == "convert"]
    assert ["vimagen", "convert", str(work / "episodes"), "--format", "scene-loc", "--out", str(work / "scene-loc"),
            "--workers", "2"] in converts
    train = next(a for a in ran if a[1] == "train")
    assert train[train.index("--sets") + 1:train.index("--sets") + 4] == ["litevlp-m", "scene_loc", "litevlp-m-retry"]
    data = [train[i + 1] for i, a in enumerate(train) if a == "--data"]
    assert data == [str(work / "litevlp-m-retry"), str(work / "aux-b"), str(work / "scene-loc")]  # aux-b: grounding
    with pytest.raises(SystemExit, match="scene_loc is not part of it"):
        learn.main(["--work", str(tmp_path / "refused"), "--mix", "--no-retry-samples", "--sets", "d-inbc,scene_loc"],
                   runner=lambda argv, log: ran.append(argv) or 0)
    assert not (tmp_path / "refused").exists()


def test_learn_benchmark_init_from_fine_tunes_another_run_s_checkpoint(learn_loop, tmp_path, capsys):
    """--init-from: no model is made; the start (a d-inbc run) is evaluated in this run's format (litevlp-m, with
    --force-format) where the untrained model would be, then trained on; the report names the start. A size option,
    a directory that is no checkpoint, and a start inside --work are refused before anything runs."""
    learn, first, _ = learn_loop
    start, work = first / "run", tmp_path / "warm"
    learn.main(["--work", str(work), *TINY_LOOP, "--max-steps", "2", "--format", "litevlp-m", "--init-from",
                str(start)], runner=in_process)
    assert not commands(work, "litevlp-train make-model") and not (work / "model").exists()
    (train,) = commands(work, "litevlp-train train")
    assert f"--model {start.resolve()} " in train and "--moc " in train
    evals = commands(work, "vimagen eval")
    assert [("--force-format" in e, f"litevlp:{start.resolve()} " in e) for e in evals] == [(True, True),
                                                                                          (False, False)]
    assert json.loads((work / "eval-untrained" / "eval.json").read_text())["config"]["format"] == "litevlp-m"
    assert json.loads((work / "run" / "config.json").read_text())["vimagen_trained_on"]["format"] == "litevlp-m"
    report = (work / "report.md").read_text()
    assert report.startswith(f"# Learning loop (litevlp-m, MOC on, from {start}, 2 episodes")
    assert "| task | start | trained |" in report
    assert json.loads((work / "report.json").read_text())["args"]["init_from"] == str(start)
    import arms  # benchmarks/, on the path since learn_loop

    arms.main([f"w={work}"])
    out = capsys.readouterr().out
    assert f"| w | warm | litevlp-m | on | {start} | 2 |" in out and "| start (untrained or --init-from) |" in out
    ran: list[list[str]] = []
    for argv, message in ((["--init-from", str(start), "--hidden", "64"], "--hidden do not go with --init-from"),
                          (["--init-from", str(tmp_path)], "is not a checkpoint"),
                          (["--init-from", str(tmp_path / "refused" / "run")], "lies inside --work")):
        with pytest.raises(SystemExit, match=message):
            learn.main(["--work", str(tmp_path / "refused"), *argv], runner=lambda argv, log: ran.append(argv) or 0)
    assert not ran and not (tmp_path / "refused").exists()


def test_the_image_cache_gives_the_samples_the_uncached_path_gives(learn_loop):
    """--image_cache_mb: each image's tiles processed once, kept by a digest of its PNG bytes, and the samples (ids, answer
    mask, tiles, grounding targets) exactly those of the uncached path; past its room images are not kept."""
    from litevlp_train.data import ConversationDataset, load_sets
    from litevlp_train.grounding import BoxIndex

    _, work, _ = learn_loop
    rows = load_sets([work / "d-inbc-retry", work / "aux-b"])
    encoder, index = ChatEncoder.from_pretrained(work / "model"), BoxIndex.from_rows(rows)
    plain, cached = ConversationDataset(rows, encoder, index), ConversationDataset(rows, encoder, index, 64)
    for _ in range(2):  # filled, then read from the cache
        for i in range(len(rows)):
            a, b = plain[i], cached[i]
            assert (a.input_ids, a.answer_mask, a.roles, a.grounding) == (b.input_ids, b.answer_mask, b.roles,
                                                                          b.grounding)
            assert len(a.images) == len(b.images) and all(torch.equal(x, y) for x, y in zip(a.images, b.images))
    frames = {c["bytes"] for c in rows["images"] for c in c}
    assert len(cached.tile_cache.tiles) == len(frames) < sum(len(r) for r in rows["image_roles"])
    kept = cached.tile_cache.tiles.values()  # keyed by 16-byte digests, counted against the room with the tiles
    assert {len(k) for k in cached.tile_cache.tiles} == {16}
    assert cached.tile_cache.room == 64 * 2**20 - sum(t.nbytes + 16 for t in kept)
    tight = ConversationDataset(rows, encoder, index, 1.5 * plain[0].images[0].nbytes / 2**20)
    tight[0], tight[1]
    assert len(tight.tile_cache.tiles) == 1


def test_learn_benchmark_refuses_the_mix_with_retry_samples_before_running_anything(tmp_path):
    """Retry samples are on by default and the 1:1 mix has none: --mix alone is refused in one line naming the fix."""
    work = tmp_path / "work"
    done = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "learn.py"), "--work", str(work), "--mix"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode != 0 and "add --no-retry-samples" in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1 and not work.exists()


def test_wilson_interval():
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from learn import wilson

    lo, hi = wilson(0, 20)
    assert lo == 0 and 16.0 < hi < 16.2
    lo, hi = wilson(10, 20)
    assert 29.9 < lo < 30.0 and 70.0 < hi < 70.2


def test_a_random_checkpoint_knows_where_its_patches_are(model):
    # InternVL's ViT starts its position embeddings at zero; a model trained from scratch would see no position.
    from litevlp_train.model import load_model
    from litevlp_train.tiny import sincos_position_embeddings

    table = load_model(model).model.vision_tower.embeddings.position_embeddings.detach()[0]
    assert torch.count_nonzero(table[0]) == 0  # the CLS row
    patches = table[1:]
    assert patches.shape[0] == 16 and torch.unique(patches, dim=0).shape[0] == 16  # every patch its own code
    torch.testing.assert_close(table, sincos_position_embeddings(4, 32)[0])


def test_compare_sweeps_draws_several_policies_in_one_plot(tmp_path):
    from vimagen.cli import app as vimagen_app

    runner = CliRunner()
    for policy in ("oracle", "detector-oracle"):
        done = runner.invoke(vimagen_app, ["sweep", "--policy", policy, "--levels", "0,0.5", "--partitions", "L1",
                                           "--tasks", "rotate", "--episodes", "1", "--workers", "1", "--out",
                                           str(tmp_path / policy)])
        assert done.exit_code == 0, done.output
    out = tmp_path / "both"
    result = runner.invoke(vimagen_app, ["compare-sweeps", str(tmp_path / "oracle"), str(tmp_path / "detector-oracle"),
                                         "--out", str(out)])
    assert result.exit_code == 0, result.output
    table = (tmp_path / "both.md").read_text()
    assert "| oracle | L1 |" in table and "| detector-oracle | L1 |" in table and "(n=1)" in table
    assert (tmp_path / "both.png").stat().st_size > 0 and "<svg" in (tmp_path / "both.svg").read_text()
    again = runner.invoke(vimagen_app, ["compare-sweeps", str(tmp_path / "oracle"), "--out", str(out)])
    assert again.exit_code != 0 and "exists" in again.output and len(again.output.strip().splitlines()) == 1
    bad = runner.invoke(vimagen_app, ["compare-sweeps", str(tmp_path), "--out", str(tmp_path / "x")])
    assert bad.exit_code != 0 and "is not a finished sweep" in bad.output


def test_arms_prints_the_arms_side_by_side_with_the_difference_and_its_interval(tmp_path, capsys):
    """benchmarks/arms.py: each arm's per-task success with n and Wilson interval, per partition, and the reference
    arm's difference from each other one with Newcombe's interval (his 1998 worked example: 56/70 - 48/80)."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    import arms

    d, lo, hi = arms.newcombe((56, 70), (48, 80))
    assert (round(d, 2), round(lo, 2), round(hi, 2)) == (20.0, 5.24, 33.39)

    def work(name: str, fmt: str, moc: str, l1: dict, l2: dict) -> Path:
        figures = {p: {"untrained": {t: {"n": 10, "success": 0, "first_parsed": 0} for t in f},
                       "trained": {t: {"n": 10, "success": s, "first_parsed": 10} for t, s in f.items()}}
                   for p, f in (("L1", l1), ("L2", l2))}
        (tmp_path / name).mkdir()
        (tmp_path / name / "report.json").write_text(json.dumps(
            {"args": {"format": fmt, "moc": moc, "tasks": "follow_order,rearrange"}, "partitions": figures,
             "curve": [], "seconds": {}}))
        return tmp_path / name

    a = work("lh-a", "litevlp-m", "None", {"rearrange": 6, "follow_order": 2}, {"rearrange": 4, "follow_order": 0})
    c = work("lh-c", "d-inbc", "None", {"rearrange": 3, "follow_order": 1}, {"rearrange": 2, "follow_order": 0})
    arms.main([f"a={a}", f"c={c}"])
    out = capsys.readouterr().out
    assert "| a | lh-a | litevlp-m | on |" in out and "| c | lh-c | d-inbc | off |" in out
    assert "Closed loop, L1" in out and "Closed loop, L2" in out
    assert out.index("| follow_order |") < out.index("| rearrange |")  # the order the runs asked for
    assert "| rearrange | 60.0 (31-83, n=10) | 30.0 (11-60, n=10) | +30.0 (" in out
    assert "| **all tasks** | 40.0 (22-61, n=20) | 20.0 (8-42, n=20) | +20.0 (" in out
    assert "| first answers parsed | 20/20 | 20/20 | |" in out and "| untrained model | 0.0 (0-16, n=20) |" in out
    # --first-actions: where each arm's first actions went on L1, from WORK/eval-trained (here the oracle's own)
    from vimagen.cli import app as vimagen_app

    done = CliRunner().invoke(vimagen_app, ["eval", "--policy", "oracle", "--partitions", "L1", "--tasks",
                                            "follow_order,rearrange", "--episodes", "1", "--workers", "1",
                                            "--out", str(a / "eval-trained")])
    assert done.exit_code == 0, done.output
    shutil.copytree(a / "eval-trained", c / "eval-trained")
    arms.main([f"a={a}", f"c={c}", "--first-actions"])
    out = capsys.readouterr().out
    assert "First actions, L1" in out
    assert "| rearrange | " + " | ".join(["1 / 0 / 0 / 0 of 1", "1 / 0 / 0 / 0 of 1", "1 of 1"] * 2) + " |" in out
    assert "| **all** | " + " | ".join(["2 / 0 / 0 / 0 of 2", "2 / 0 / 0 / 0 of 2", "2 of 2"] * 2) + " |" in out
    with pytest.raises(SystemExit, match="has no report.json"):
        arms.main([f"a={a}", f"b={tmp_path / 'missing'}"])
    with pytest.raises(SystemExit, match="LABEL=WORK"):
        arms.main([str(a)])
