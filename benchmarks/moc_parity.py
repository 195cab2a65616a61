"""MOC parity at small scale: the same random model trained on litevlp-m (history and goal images) with MOC and
without, for the same steps and data order; held-out answer-token accuracy and loss, and wall time.

    python benchmarks/moc_parity.py                          # CPU default; resumable with the same --work
    python benchmarks/moc_parity.py --device cuda --steps 3000 --preset base

LiteVLP's claim (full model, GPUs): about 60 % fewer image tokens, 47.5 % less training time, 79.2 vs 79.6 %
success. Here the LLM is made wider than the ViT (as InternVL2-1B's 0.5 B Qwen2 dwarfs the per-token ViT cost) and
the tiles are 224 px (64 tokens an image), so the image tokens MOC drops are a real share of the step. Every stage
is a vimagen / litevlp-train command, printed; the table is also written to WORK/report.md.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from learn import HELD_OUT_SEED, Stages  # noqa: E402

from converters.formats import LITEVLP_M  # noqa: E402
from vimagen.writers import write_text_atomic  # noqa: E402

TASKS = "follow_order,rearrange,twist,pick_in_order_then_restore,manipulate_old_neighbor,rotate"


def run_figures(run: Path) -> dict:
    """Step times (from the log's train_runtime and steps), the last held-out figures and MOC's drop."""
    state = json.loads((run / "trainer_state.json").read_text())
    history = state["log_history"]
    held = [h for h in history if "eval_token_accuracy" in h]
    end = [h for h in history if "train_runtime" in h]
    last = held[-1] if held else {}
    runtime = end[-1]["train_runtime"] if end else float("nan")
    eval_seconds = sum(h.get("eval_seconds", 0.0) for h in held)
    return {"steps": state["global_step"], "train_seconds": runtime - eval_seconds,
            "step_seconds": (runtime - eval_seconds) / max(state["global_step"], 1),
            "token_accuracy": last.get("eval_token_accuracy"), "loss": last.get("eval_loss"),
            "coord_accuracy": last.get("eval_coord_accuracy"), "curve": held,
            "moc_drop": next((h["moc_drop_rate"] for h in reversed(history) if "moc_drop_rate" in h), None)}


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    work = args.work.resolve()
    work.mkdir(parents=True, exist_ok=True)
    stages = Stages(work / "moc_parity.log")
    model = prepare(args, work, stages)
    figures = {name: train(args, work, stages, model, name, flag) for name, flag in (("moc", "--moc"),
                                                                                     ("no-moc", "--no_moc"))}
    text = report(args, figures, stages)
    write_text_atomic(work / "report.md", text)
    write_text_atomic(work / "report.json", json.dumps(figures, indent=2, default=str))
    print(text)


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--work", type=Path, default=Path("moc-parity-work"))
    p.add_argument("--tasks", default=TASKS)
    p.add_argument("--episodes-per-task", type=int, default=100)
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("--batch", type=int, default=8)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--preset", default="small")
    p.add_argument("--hidden", type=int, default=256)
    p.add_argument("--layers", type=int, default=4)
    p.add_argument("--vision-hidden", type=int, default=64)
    p.add_argument("--vision-layers", type=int, default=2)
    p.add_argument("--image-size", type=int, default=224)
    p.add_argument("--max-tiles", type=int, default=1,
                   help="1: one tile per image; >1: InternVL's dynamic tiling (a 256x128 frame: 2 tiles + thumbnail)")
    p.add_argument("--held-out-samples", type=int, default=96)
    p.add_argument("--device", default="cpu", choices=["cpu", "cuda"])
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--seed", type=int, default=0)
    return p.parse_args(argv)


def prepare(args: argparse.Namespace, work: Path, stages: Stages) -> Path:
    """The episodes and held-out episodes, their litevlp-m conversions and the random model; returns the model."""
    n_tasks = len(args.tasks.split(","))
    stages.run("generate", ["vimagen", "generate", "--tasks", args.tasks, "--n", str(args.episodes_per_task * n_tasks),
                            "--out", str(work / "episodes"), "--workers", str(args.workers)])
    stages.run("generate", ["vimagen", "generate", "--tasks", args.tasks, "--n", str(8 * n_tasks), "--seed",
                            str(HELD_OUT_SEED), "--out", str(work / "held-out-episodes"), "--workers", "1"])
    for source, target in (("episodes", LITEVLP_M), ("held-out-episodes", "held-out")):
        stages.run("convert", ["vimagen", "convert", str(work / source), "--format", LITEVLP_M, "--out",
                               str(work / target), "--workers", str(args.workers)])
    model = work / "model"
    if not (model / "config.json").exists():
        stages.run("make-model", ["litevlp-train", "make-model", str(model), "--preset", args.preset,
                                  "--hidden", str(args.hidden), "--layers", str(args.layers),
                                  "--vision-hidden", str(args.vision_hidden), "--vision-layers",
                                  str(args.vision_layers), "--image-size", str(args.image_size),
                                  "--vocab-from", str(work / "litevlp-m"), "--seed", str(args.seed)])
    return model


def train(args: argparse.Namespace, work: Path, stages: Stages, model: Path, name: str, flag: str) -> dict:
    """One training run (kept when its weights exist: the benchmark resumes) and its figures."""
    device = ["--bf16", "True"] if args.device == "cuda" else ["--use_cpu", "True"]
    run = work / f"run-{name}"
    if not (run / "model.safetensors").exists():
        stages.run(f"train {name}", [
            "litevlp-train", "train", "--data", str(work / "litevlp-m"), "--model", str(model), "--out", str(run),
            flag, "--max_tiles", str(args.max_tiles), "--freeze_vision", "False", "--max_steps", str(args.steps),
            "--per_device_train_batch_size", str(args.batch), "--learning_rate", str(args.lr), "--warmup_steps",
            "0.05", "--logging_steps", "25",
            "--save_steps", str(10 * args.steps), "--seed", str(args.seed), "--eval_every", str(args.steps // 3),
            "--held_out", str(work / "held-out"), "--held_out_samples", str(args.held_out_samples),
            "--dataloader_num_workers", "0", *device])
    return run_figures(run)


def report(args: argparse.Namespace, figures: dict, stages: Stages) -> str:
    """The Markdown table: MOC against no MOC, the held-out curve and the time split."""
    moc, plain = figures["moc"], figures["no-moc"]
    lines = [f"# MOC parity ({args.tasks}; {args.episodes_per_task} episodes per task; {args.steps} steps, batch "
             f"{args.batch}; LLM {args.hidden}x{args.layers}, ViT {args.vision_hidden}x{args.vision_layers}, "
             f"{args.image_size}-px tiles, at most {args.max_tiles} per image; device {args.device})", "",
             "| | MOC | no MOC | difference |", "|---|---:|---:|---:|"]

    def row(label, key, fmt="{:.4f}", scale=1.0):
        a, b = moc.get(key), plain.get(key)
        if a is None or b is None:
            lines.append(f"| {label} | {a} | {b} | |")
            return
        lines.append(f"| {label} | {fmt.format(a * scale)} | {fmt.format(b * scale)} | {fmt.format((a - b) * scale)} |")

    row("held-out answer-token accuracy (%)", "token_accuracy", "{:.2f}", 100)
    row("held-out loss", "loss")
    row("held-out coordinate-digit accuracy (%)", "coord_accuracy", "{:.2f}", 100)
    row("training seconds (evaluation excluded)", "train_seconds", "{:.0f}")
    row("seconds per step", "step_seconds", "{:.3f}")
    ratio = moc["step_seconds"] / plain["step_seconds"]
    lines += ["", f"Step time MOC / no MOC: **{ratio:.2f}x** (target <= 0.6x). MOC dropped "
              f"{moc['moc_drop'] if moc['moc_drop'] is not None else 'n/a'} of the image tokens (last log).", "",
              "Held-out curve (step: MOC acc / no-MOC acc):"]
    for a, b in zip(moc["curve"], plain["curve"]):
        lines.append(f"- step {a['step']}: {100 * a['eval_token_accuracy']:.2f} / {100 * b['eval_token_accuracy']:.2f}")
    total = sum(stages.times.values())
    lines += ["", "Time split (this invocation): " + ", ".join(f"{k} {v:.0f} s" for k, v in stages.times.items())
              + f", total {total:.0f} s"]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
