"""The whole learning loop in one command: generate, convert, build a model, train from scratch, evaluate, report.

    python benchmarks/learn.py                      # the CPU default (see DEFAULTS below); resumable
    python benchmarks/learn.py --device cuda --preset base --episodes-per-task 4000 --train-minutes 60

Every stage is a vimagen / litevlp-train command, printed before it runs, so the loop is reproducible by hand;
each resumes (the same command again continues where it stopped), so the script may be stopped and started again
with the same --work. What it prints at the end:
- per-task closed-loop success (L1, seeds from --first-seed, `vimagen eval`) of the untrained model and the trained
  one, with n and Wilson 95 % intervals, and the share of first answers that parse;
- the learning curve: the figures logged during training (held-out answer-token and coordinate-digit accuracy,
  closed-loop success on a few episodes, the first pick's distance to the asked object and its spread);
- the time split over the stages.
The report is also written to WORK/report.md and WORK/report.json.
"""

from __future__ import annotations

import argparse
import json
import shlex
import subprocess
import sys
import time
from pathlib import Path

from litevlp_train.tiny import TOKENIZER_STYLES
from vimagen.evaluation.summary import wilson  # Wilson 95 % interval, percent

TASKS = "visual_manipulation,rotate,scene_understanding,novel_noun"
HELD_OUT_SEED = 100_000  # train-partition seeds far from the training blocks (0 ...)
# Chosen by measurement on the 2-core CPU machine (the runs are in the closing note of the learning-loop issue).
DEFAULTS = dict(
    preset="small", tokenizer="phrases", episodes_per_task=1000, sets="d-inbc,obj_loc", batch=8, lr=1.5e-3,
    warmup=0.03, train_minutes=90.0, max_steps=32000, grounding_weight=1.0, eval_every=2500, eval_episodes=20,
    loop_episodes=2, mix=False, group_by_length=False, retry_samples=True,
)


class Stages:
    """Runs the loop's commands, each printed and timed."""

    def __init__(self, log: Path):
        self.times: dict[str, float] = {}
        self.log = log

    def run(self, name: str, argv: list[str]) -> None:
        line = " ".join(shlex.quote(a) for a in argv)
        print(f"[{time.strftime('%H:%M:%S')}] {name}: {line}", flush=True)
        t0 = time.perf_counter()
        with self.log.open("a") as log:
            log.write(f"\n$ {line}\n")
            log.flush()
            done = subprocess.run(argv, stdout=log, stderr=subprocess.STDOUT)
        self.times[name] = self.times.get(name, 0.0) + time.perf_counter() - t0
        if done.returncode:
            tail = self.log.read_text().splitlines()[-5:]
            sys.exit(f"learn: {name} failed (exit {done.returncode}); see {self.log}:\n" + "\n".join(tail))


def eval_figures(out: Path) -> dict:
    """Per task: episodes, successes and first answers that parse, read from an eval's shards."""
    import pyarrow.parquet as pq

    tasks: dict[str, dict] = {}
    for shard in sorted(out.glob("*.parquet")):
        for row in pq.read_table(shard, columns=["task", "success", "step_records"]).to_pylist():
            t = tasks.setdefault(row["task"], {"n": 0, "success": 0, "first_parsed": 0})
            t["n"] += 1
            t["success"] += bool(row["success"])
            steps = row["step_records"] or []
            t["first_parsed"] += bool(steps) and steps[0]["parse_error"] is None
    return tasks


def _states(run: Path) -> list[Path]:
    """trainer_state.json of the final model, then of the checkpoints from the newest: those that exist."""
    states = [run / "trainer_state.json"] + sorted(run.glob("checkpoint-*/trainer_state.json"),
                                                   key=lambda p: -int(p.parent.name.split("-")[-1]))
    return [s for s in states if s.exists()]


def trained_seconds(run: Path) -> float | None:
    """The training clock of the time budget (litevlp_train.callbacks.TimeBudget) at the newest saved state: every
    invocation's training together, where the time split counts only this one's."""
    from litevlp_train.callbacks import TimeBudget

    for state in _states(run):
        if (spent := TimeBudget.spent_in(json.loads(state.read_text()).get("stateful_callbacks", {}))) is not None:
            return spent
    return None


def curve(run: Path) -> list[dict]:
    """The eval_* entries of the run's log history (trainer_state.json of the final model or last checkpoint)."""
    states = _states(run)
    if not states:
        return []
    history = json.loads(states[0].read_text())["log_history"]
    loss = {h["step"]: h["loss"] for h in history if "loss" in h}
    rows = [h for h in history if any(k.startswith("eval_") for k in h)]
    for r in rows:
        r["train_loss"] = loss.get(r["step"], loss.get(max((s for s in loss if s <= r["step"]), default=0)))
    return rows


def report(args, stages: Stages, work: Path) -> str:
    before, after = eval_figures(work / "eval-untrained"), eval_figures(work / "eval-trained")
    lines = [f"# Learning loop ({args.preset}, {args.episodes_per_task} episodes per task, sets {args.sets}"
             f"{' (1:1 mix)' if args.mix else ''}{', retry samples' if args.retry_samples else ''}"
             f"{', grouped by length' if args.group_by_length else ''}, "
             f"batch {args.batch}, lr {args.lr}, grounding weight {args.grounding_weight}, seed {args.seed}, "
             f"device {args.device})", "",
             f"Closed loop: L1, {args.eval_episodes} episodes per task, seeds {args.first_seed}.. "
             "(success %, Wilson 95 % interval; first answers that parse).", "",
             "| task | untrained | trained | 95 % CI | first answers parsed |", "|---|---|---|---|---|"]
    tot = {"n": 0, "success": 0, "first_parsed": 0}
    rates = []
    for task in args.tasks.split(","):
        b, a = before.get(task, {"n": 0, "success": 0}), after.get(task, {"n": 0, "success": 0, "first_parsed": 0})
        lo, hi = wilson(a["success"], a["n"])
        rate = 100 * a["success"] / max(a["n"], 1)
        rates.append(rate)
        lines.append(f"| {task} | {100 * b['success'] / max(b['n'], 1):.1f} (n={b['n']}) | {rate:.1f} (n={a['n']}) | "
                     f"{lo:.1f}-{hi:.1f} | {a['first_parsed']}/{a['n']} |")
        for k in tot:
            tot[k] += a.get(k, 0)
    lo, hi = wilson(tot["success"], tot["n"])
    b_tot = sum(v["success"] for v in before.values()), sum(v["n"] for v in before.values())
    lines.append(f"| **mean** | {100 * b_tot[0] / max(b_tot[1], 1):.1f} (n={b_tot[1]}) | "
                 f"**{sum(rates) / max(len(rates), 1):.1f}** (n={tot['n']}) | {lo:.1f}-{hi:.1f} | "
                 f"{tot['first_parsed']}/{tot['n']} ({100 * tot['first_parsed'] / max(tot['n'], 1):.0f} %) |")
    lines += ["", "Learning curve (logged during training; held-out teacher-forced figures, and closed-loop figures on "
              f"{args.loop_episodes} episodes per task of seeds {args.first_seed + 10_000}..):", "",
              "| step | train loss | held-out loss | token acc | coord-digit loss | coord-digit acc | success | "
              "pick dist (m) | picks within 4 cm | pick spread (m) |", "|---|---|---|---|---|---|---|---|---|---|"]

    def f(v, fmt="{:.3f}"):
        return "" if v is None else fmt.format(v)

    for r in curve(work / "run"):
        lines.append(f"| {r['step']} | {f(r.get('train_loss'))} | {f(r.get('eval_loss'))} | "
                     f"{f(r.get('eval_token_accuracy'))} | {f(r.get('eval_coord_loss'))} | "
                     f"{f(r.get('eval_coord_accuracy'))} | {f(r.get('eval_success'), '{:.2f}')} | "
                     f"{f(r.get('eval_pick_distance'))} | {f(r.get('eval_pick_near'), '{:.2f}')} | "
                     f"{f(r.get('eval_pick_spread'))} |")
    total = sum(stages.times.values())
    lines += ["", "Time split (this invocation; a resumed stage counts only what it did now):", "",
              "| stage | seconds | share |", "|---|---|---|"]
    lines += [f"| {k} | {v:.0f} | {100 * v / max(total, 1e-9):.0f} % |" for k, v in stages.times.items()]
    lines.append(f"| total | {total:.0f} | |")
    if (spent := trained_seconds(work / "run")) is not None:
        lines += ["", "Training clock over every invocation (the time budget's count, resumes included): "
                  f"{spent:.0f} s ({spent / 60:.1f} min of {args.train_minutes:g})."]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--work", type=Path, default=Path("learn-work"), help="Working directory (resumable).")
    p.add_argument("--tasks", default=TASKS)
    p.add_argument("--episodes-per-task", type=int, default=DEFAULTS["episodes_per_task"])
    p.add_argument("--sets", default=DEFAULTS["sets"],
                   help="Sets trained on: d-inbc plus any of aux-b's obj_loc, obj_det, act_pred, fut_pred.")
    p.add_argument("--mix", action="store_true", default=DEFAULTS["mix"],
                   help="LLaRA's 1:1 mix: each auxiliary set capped at the D-inBC count (`vimagen convert --mix`), "
                        "instead of all of aux-b's samples beside D-inBC.")
    p.add_argument("--group-by-length", action="store_true", default=DEFAULTS["group_by_length"],
                   help="Batches of samples of like length (the Trainer's group_by_length): less padding per step.")
    p.add_argument("--retry-samples", action=argparse.BooleanOptionalAction, default=DEFAULTS["retry_samples"],
                   help="Add D-inBC's retry samples (`vimagen convert --retry-samples`: the request after a missed "
                        "pick, answered with the episode's own action) and train on their set d-inbc-retry "
                        "(the default; --no-retry-samples trains on D-inBC alone).")
    p.add_argument("--preset", default=DEFAULTS["preset"], help="make-model preset (tiny, small, base, large).")
    p.add_argument("--tokenizer", default=DEFAULTS["tokenizer"], choices=TOKENIZER_STYLES,
                   help="make-model's tokenizer style (words: one token per word wherever it stands).")
    p.add_argument("--hidden", type=int)
    p.add_argument("--layers", type=int)
    p.add_argument("--heads", type=int)
    p.add_argument("--image-size", type=int)
    p.add_argument("--downsample-ratio", type=float, help="make-model's pixel shuffle (0.5, or 1.0: 4x the tokens)")
    p.add_argument("--grounding-weight", type=float, default=DEFAULTS["grounding_weight"],
                   help="Weight of the image-token grounding loss (litevlp_train.grounding); 0: off.")
    p.add_argument("--batch", type=int, default=DEFAULTS["batch"])
    p.add_argument("--lr", type=float, default=DEFAULTS["lr"])
    p.add_argument("--warmup", type=float, default=DEFAULTS["warmup"])
    p.add_argument("--max-steps", type=int, default=DEFAULTS["max_steps"])
    p.add_argument("--train-minutes", type=float, default=DEFAULTS["train_minutes"],
                   help="Training stops at this wall-clock budget even before --max-steps.")
    p.add_argument("--eval-every", type=int, default=DEFAULTS["eval_every"])
    p.add_argument("--loop-episodes", type=int, default=DEFAULTS["loop_episodes"],
                   help="Closed-loop episodes per task at each measurement during training.")
    p.add_argument("--eval-episodes", type=int, default=DEFAULTS["eval_episodes"])
    p.add_argument("--first-seed", type=int, default=200_000)
    p.add_argument("--max-tokens", type=int, default=192,
                   help="Longest answer generated in closed loop (an untrained model writes to the limit).")
    p.add_argument("--device", default="cpu", choices=["cpu", "cuda"])
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--seed", type=int, default=0, help="Seed of the model's weights and of the training order.")
    args = p.parse_args(argv)
    sets = [s for s in args.sets.split(",") if s]
    aux = [s for s in sets if s != "d-inbc"]
    unknown = set(aux) - {"obj_loc", "obj_det", "act_pred", "fut_pred"}
    if "d-inbc" not in sets or unknown:
        sys.exit("learn: --sets must hold d-inbc and only aux-b's obj_loc, obj_det, act_pred, fut_pred "
                 f"(got {args.sets})")
    mixed = args.mix and bool(aux or args.grounding_weight)  # aux-b --mix then holds the D-inBC samples
    if mixed and args.retry_samples:  # refused before anything is run
        sys.exit("learn: retry samples (on by default) and --mix do not go together: the mix's D-inBC samples have "
                 "no retries; add --no-retry-samples to train on the mix")

    work = args.work.resolve()
    work.mkdir(parents=True, exist_ok=True)
    stages = Stages(work / "learn.log")
    vimagen, trainer = ["vimagen"], ["litevlp-train"]
    n_tasks = len(args.tasks.split(","))
    stages.run("generate", vimagen + ["generate", "--tasks", args.tasks, "--n", str(args.episodes_per_task * n_tasks),
                                      "--out", str(work / "episodes"), "--workers", str(args.workers)])
    stages.run("generate", vimagen + ["generate", "--tasks", args.tasks, "--n", str(10 * n_tasks), "--seed",
                                      str(HELD_OUT_SEED), "--out", str(work / "held-out-episodes"), "--workers", "1"])
    main_set = work / ("d-inbc-retry" if args.retry_samples else "d-inbc")
    if not mixed:
        stages.run("convert", vimagen + ["convert", str(work / "episodes"), "--format", "d-inbc", "--out",
                                         str(main_set), "--workers", str(args.workers),
                                         *(["--retry-samples"] if args.retry_samples else [])])
    if args.retry_samples:
        sets.append("d-inbc-retry")
    stages.run("convert", vimagen + ["convert", str(work / "held-out-episodes"), "--format", "d-inbc", "--out",
                                     str(work / "held-out"), "--workers", "1"])
    data = [main_set]
    if aux or args.grounding_weight:  # the grounding targets come from aux-b's obj_det boxes
        data = [work / "aux-b-mix"] if mixed else data + [work / "aux-b"]
        stages.run("convert", vimagen + ["convert", str(work / "episodes"), "--format", "aux-b", "--out",
                                         str(data[-1]), "--workers", str(args.workers),
                                         *(["--mix"] if mixed else [])])
    model = work / "model"
    if not (model / "config.json").exists():
        size = [f"--{k.replace('_', '-')}={v}" for k in ("hidden", "layers", "heads", "image_size", "downsample_ratio")
                if (v := getattr(args, k)) is not None]
        vocab = [a for d in data for a in ("--vocab-from", str(d))]
        stages.run("make-model", trainer + ["make-model", str(model), "--preset", args.preset, *size, *vocab,
                                            "--tokenizer", args.tokenizer, "--seed", str(args.seed)])
    common_eval = ["--partitions", "L1", "--tasks", args.tasks, "--episodes", str(args.eval_episodes),
                   "--first-seed", str(args.first_seed), "--max-tokens", str(args.max_tokens),
                   "--workers", "1" if args.device == "cuda" else str(args.workers)]
    stages.run("eval untrained", vimagen + ["eval", "--policy", f"litevlp:{model}", *common_eval,
                                            "--out", str(work / "eval-untrained")])
    run = work / "run"
    train = trainer + ["train", *[a for d in data for a in ("--data", str(d))], "--model", str(model), "--out",
                       str(run), "--no-moc", "--sets", *sets, "--freeze_vision", "False",
                       "--max_steps", str(args.max_steps), "--time_budget_minutes", str(args.train_minutes),
                       "--per_device_train_batch_size", str(args.batch), "--learning_rate", str(args.lr),
                       "--warmup_steps", str(args.warmup), "--weight_decay", "0.01",
                       "--grounding_weight", str(args.grounding_weight), "--logging_steps", "50",
                       "--save_steps", "500", "--save_total_limit", "2", "--seed", str(args.seed),
                       "--eval_every", str(args.eval_every), "--held_out", str(work / "held-out"),
                       "--eval_tasks", args.tasks, "--eval_episodes", str(args.loop_episodes),
                       "--eval_first_seed", str(args.first_seed + 10_000), "--dataloader_num_workers", "0"]
    train += ["--bf16", "True"] if args.device == "cuda" else ["--use_cpu", "True"]
    if args.group_by_length:
        train += ["--train_sampling_strategy", "group_by_length"]
    if not (run / "model.safetensors").exists():
        stages.run("train", train)
    stages.run("eval trained", vimagen + ["eval", "--policy", f"litevlp:{run}", *common_eval,
                                          "--out", str(work / "eval-trained")])
    text = report(args, stages, work)
    (work / "report.md").write_text(text)
    (work / "report.json").write_text(json.dumps({"args": {k: str(v) for k, v in vars(args).items()},
                                                  "untrained": eval_figures(work / "eval-untrained"),
                                                  "trained": eval_figures(work / "eval-trained"),
                                                  "curve": curve(run), "seconds": stages.times}, indent=2))
    print(text)


if __name__ == "__main__":
    main()
