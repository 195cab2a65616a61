"""Where a training step of the learning loop goes: data (row read, PNG decode, image processing, tokenise,
collate), forward, backward and optimizer, on d-inbc and litevlp-m, at learn.py's model size; then the Trainer's own
step as learn.py trains today and with the decoded images cached, in the same run.

    python benchmarks/train_step.py [--episodes-per-task 6] [--steps 8] [--formats d-inbc,litevlp-m]
    python benchmarks/train_step.py --formats litevlp-m --moc-ablation [--downsample-ratio 1.0]   # MOC on vs off
    python benchmarks/train_step.py --formats litevlp-m --max-history 4,2,1,0     # fewer history images
    python benchmarks/train_step.py --formats litevlp-m --group-by-length --steps 60    # batches of like length

Each format gets learn.py's data and model at a few episodes per task (`benchmarks/learn.py`'s LearnOptions:
d-inbc on its one-step tasks, litevlp-m on the long-horizon ones, retry samples and aux-b's obj_loc, the grounding
loss, the small preset with its phrases tokenizer learned from the data, batch 8, MOC as learn.py sets it). Parts:
a plain loop over batches drawn as the Trainer draws them (random order, seeded), each part timed apart, medians
over --steps after a warm-up step. Trainer: `litevlp_train.train`'s trainer with learn.py's options for --steps
steps, the time from one step's end to the next (its data loading included), median. Few steps, so that the whole
run stays within a few minutes on the 2-core machine. --moc-ablation adds the same step with MOC off (issue 28's
arm (b)) beside each format that trains with MOC, and the ratio of the two; --downsample-ratio 1.0 gives the model
4x the image tokens a frame (MOC drops image tokens only, so its gain grows with their share of the sequence).
--group-by-length adds the step with the other sampling than learn.py's: random batches where learn.py groups them
by length (litevlp-m), batches of like length where it does not (d-inbc; `learn.py --group-by-length`). A batch costs
its longest sample, so the padding's share of the LLM slots is printed beside the tokens, and the mean step beside
the median: where short and long batches alternate, the mean is what sets the steps a minute.
"""

from __future__ import annotations

import argparse
import itertools
import statistics
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from learn import ANSWER_MODES, ONE_STEP_TASKS, TASK_GROUPS, LearnOptions, trainer_options

PARTS = ("read", "decode", "image processing", "tokenise", "grounding", "collate", "forward", "backward",
         "optimizer")
DATA_PARTS = PARTS[:6]


def prepare(fmt: str, episodes: int, root: Path, downsample_ratio: float | None = None,
            max_history: int | None = None, answer: str = "multi") -> tuple[LearnOptions, list[Path], Path]:
    """learn.py's conversions and untrained model of `fmt` at `episodes` episodes per task, under `root` (the
    episodes in root's parent, generated once for every `max_history` of a format)."""
    from dataclasses import replace

    from converters.convert import ConvertOptions, convert_dataset
    from litevlp_train.tiny import PRESETS, make_model

    tasks = ",".join(ONE_STEP_TASKS if fmt == "d-inbc" else TASK_GROUPS["long-horizon"])
    o = LearnOptions(work=root, format=fmt, tasks=tasks, episodes_per_task=episodes,
                     max_history=max_history, answer=answer).resolved()
    generated = root.parent / "episodes"
    if not generated.exists():
        subprocess.run(["vimagen", "generate", "--tasks", o.task_list, "--n", str(episodes * len(o.task_names)),
                        "--out", str(generated), "--workers", "1"], check=True, capture_output=True)
    data = [root / o.main_set, root / "aux-b"]
    convert_dataset(generated, data[0], ConvertOptions(fmt, answer, max_history=max_history,
                                                       retries=o.retry_samples or None), workers=1)
    convert_dataset(generated, data[1], ConvertOptions("aux-b"), workers=1)
    size = PRESETS[o.preset] if downsample_ratio is None else replace(PRESETS[o.preset],
                                                                        downsample_ratio=downsample_ratio)
    model = make_model(root / "model", size, data=data, seed=o.seed, tokenizer=o.tokenizer)
    return o, data, model


def parsed(o: LearnOptions, data: list[Path], model: Path, out: Path, steps: int, extra: list[str]):
    """`litevlp-train train`'s arguments for learn.py's run, `steps` steps long, with no evaluation or saving."""
    from litevlp_train.arguments import parse

    return parse(["--model", str(model), "--data", *map(str, data), "--output_dir", str(out), "--moc",
                  str(o.uses_moc), *trainer_options(o, o.work), "--max_steps", str(steps), "--eval_every", "0",
                  "--save_steps", "100000", "--logging_steps", "100000", "--report_to", "none", *extra])


def part_times(args, steps: int) -> dict[str, list[float]]:
    """Each part of `steps` training steps (after one to warm up), timed apart, in seconds. With
    --image_cache_mb in `args` the cache is filled first (every sample once: the epochs after the first), and
    "decode" is the cache's lookup."""
    import torch

    from litevlp_train.data import decode_images, row_turns
    from litevlp_train.grounding import sample_targets
    from litevlp_train.train import LiteVLPTrainer, build

    model, encoder, dataset, collator = build(*args[:3])
    cache = warm(dataset)
    trainer = LiteVLPTrainer(model=model, args=args[2], train_dataset=dataset, data_collator=collator)
    optimizer = trainer.create_optimizer()
    batch_size = args[2].per_device_train_batch_size
    torch.manual_seed(args[2].seed)  # the sampler draws from torch's generator, as the Trainer seeds it
    order = list(trainer._get_train_sampler(dataset))
    times: dict[str, list[float]] = defaultdict(list)
    model.train()
    for step in range(steps + 1):
        lap = Laps(times if step else defaultdict(list))  # the first step warms up
        rows = [dataset.rows[i] for i in order[step * batch_size:(step + 1) * batch_size]]
        lap("read")
        if cache is None:
            images = [decode_images(r["images"]) for r in rows]
            lap("decode")
            for im in images:
                encoder.tiles(im)  # what encode does to them again below: tokenise is encode's time less this
            lap("image processing")
            features = [encoder.encode(*row_turns(r), im, r["image_roles"]) for r, im in zip(rows, images)]
        else:
            tiles = [[cache(encoder, c) for c in r["images"]] for r in rows]
            lap("decode")
            lap("image processing")
            features = [encoder.encode(*row_turns(r), t, r["image_roles"], tiled=True) for r, t in zip(rows, tiles)]
        lap("encode")
        if dataset.grounding is not None:
            for r, f in zip(rows, features):
                f.grounding = sample_targets(dataset.grounding, r["episode"], r["step"], f.roles,
                                             [t.shape[0] for t in f.images], encoder.image_seq_length)
        lap("grounding")
        batch = collator(features)
        lap("collate")
        loss = model(**batch).loss
        lap("forward")
        loss.backward()
        lap("backward")
        torch.nn.utils.clip_grad_norm_(model.parameters(), args[2].max_grad_norm)  # as the Trainer does
        optimizer.step()
        optimizer.zero_grad(set_to_none=True)
        lap("optimizer")
        lap.count("tokens", float(batch["attention_mask"].sum()) / len(rows))  # after the step: in no part's time
        lap.count("image tokens", float((batch["input_ids"] == encoder.context_id).sum()) / len(rows))
        lap.count("padding", 1 - float(batch["attention_mask"].sum()) / batch["attention_mask"].numel())
    times["tokenise"] = [max(e - i, 0.0) for e, i in zip(times.pop("encode"), times["image processing"])]
    return times


class Laps:
    """Times the parts of one step into `times`, each part from the end of the one before."""

    def __init__(self, times: dict[str, list[float]]):
        self.times, self.last = times, time.perf_counter()

    def __call__(self, name: str) -> None:
        now = time.perf_counter()
        self.times[name].append(now - self.last)
        self.last = now

    def count(self, name: str, value: float) -> None:
        """A figure of the step that is not a time (tokens a sample), kept beside the parts."""
        self.times[name].append(value)


def warm(dataset):
    """The dataset's tile cache (None without one), filled by encoding every sample once."""
    for i in range(len(dataset) if dataset.tile_cache is not None else 0):
        dataset[i]
    return dataset.tile_cache


def trainer_step_times(args) -> list[float]:
    """The Trainer's steps, end to end (data loading included): seconds between step ends, the first dropped.
    With --image_cache_mb the cache is filled first (the steady state of the epochs after the first)."""
    from transformers import TrainerCallback

    from litevlp_train.train import LiteVLPTrainer, build

    ends: list[float] = []

    class StepEnds(TrainerCallback):
        def on_step_end(self, args, state, control, **kwargs):
            ends.append(time.perf_counter())

    model, _, dataset, collator = build(*args[:3])
    warm(dataset)
    trainer = LiteVLPTrainer(model=model, args=args[2], train_dataset=dataset, data_collator=collator,
                             callbacks=[StepEnds()])
    trainer.train()
    return [b - a for a, b in itertools.pairwise(ends[1:])]


def median_ms(values: list[float]) -> float:
    return 1000 * statistics.median(values) if values else 0.0


def mean_ms(values: list[float]) -> float:
    return 1000 * statistics.fmean(values) if values else 0.0


def report(fmt: str, o: LearnOptions, n_samples: int, parts: dict[str, dict[str, list[float]]],
           trainer: dict[str, list[float]]) -> list[str]:
    """The parts of a step (medians, ms) under each of `parts`' set-ups side by side, then the Trainer's step."""
    ms = {setup: {name: median_ms(t[name]) for name in PARTS} for setup, t in parts.items()}
    totals = {setup: sum(m.values()) for setup, m in ms.items()}
    data = {setup: sum(m[name] for name in DATA_PARTS) for setup, m in ms.items()}

    def cells(values: dict[str, float], share: bool = True) -> str:
        return " | ".join(f"{v:.1f}" + (f" ({100 * v / max(totals[k], 1e-9):.0f} %)" if share else "")
                          for k, v in values.items())

    history = "".join(f", {phrase}" for phrase in o.layout_phrases)
    lines = [f"## {fmt} ({len(o.task_names)} tasks, {n_samples} samples, preset {o.preset}, batch {o.batch}, "
             f"MOC {'on' if o.uses_moc else 'off'}, grounding weight {o.grounding_weight}{history})", "",
             "| part | " + " | ".join(f"{k}: ms (share)" for k in ms) + " |", "|---|" + "---|" * len(ms)]
    lines += [f"| {name} | {cells({k: m[name] for k, m in ms.items()})} |" for name in PARTS]
    lines += [f"| **data** | {cells(data)} |", f"| **step** | {cells(totals, share=False)} |"]
    lines += [f"| {name} a sample (LLM sequence) | " + " | ".join(f"{statistics.median(t[name]):.0f}"
                                                            for t in parts.values()) + " |"
              for name in ("tokens", "image tokens")]
    lines += ["| padding, share of the LLM slots (mean) | " + " | ".join(f"{100 * statistics.fmean(t['padding']):.0f} %"
                                                                      for t in parts.values()) + " |"]
    lines += ["",
              "| Trainer step | ms (median) | ms (mean) | steps |", "|---|---|---|---|"]
    lines += [f"| {name} | {median_ms(v):.1f} | {mean_ms(v):.1f} | {len(v)} |" for name, v in trainer.items()]
    return lines + [""]


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--formats", default="d-inbc,litevlp-m", help="Comma list of d-inbc, litevlp-m.")
    p.add_argument("--episodes-per-task", type=int, default=6)
    p.add_argument("--steps", type=int, default=8, help="Timed steps of each measurement (after a warm-up).")
    p.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's).")
    p.add_argument("--image-cache-mb", type=float, default=2048, help="The cache the \"after\" figures use.")
    p.add_argument("--moc-ablation", action="store_true",
                   help="Also time each MOC format's step with MOC off, and print the ratio.")
    p.add_argument("--downsample-ratio", type=float, default=None,
                   help="The model's pixel shuffle (1.0: 4x the image tokens; default: the preset's).")
    p.add_argument("--max-history", default=None,
                   help="litevlp-m: comma list of earlier observations as images (`learn.py --max-history`), "
                        "each measured in turn on the same episodes (default: the converter's, 4).")
    p.add_argument("--answer", default="multi", choices=ANSWER_MODES,
                   help="The main sets' answers (`learn.py --answer`): every remaining action, or the next one.")
    p.add_argument("--group-by-length", action="store_true",
                   help="Also time the step with the other sampling than learn.py's (random or grouped by length).")
    args = p.parse_args(argv)
    histories = [int(h) for h in args.max_history.split(",")] if args.max_history else [None]
    import torch

    if args.threads:
        torch.set_num_threads(args.threads)
    lines = [f"# One training step, split (torch {torch.__version__}, {torch.get_num_threads()} threads)", ""]
    with tempfile.TemporaryDirectory(prefix="train-step-") as tmp:
        for fmt, history in [(f, h) for f in args.formats.split(",") for h in
                             (histories if f == "litevlp-m" else [None])]:
            root = Path(tmp) / fmt / f"history-{history}"
            t0 = time.perf_counter()
            o, data, model = prepare(fmt, args.episodes_per_task, root, args.downsample_ratio, history,
                                     args.answer)
            print(f"{fmt}: data and model in {time.perf_counter() - t0:.0f} s", flush=True)
            setups = {"as learn.py trains": [], f"image cache {args.image_cache_mb:g} MB":
                      ["--image_cache_mb", str(args.image_cache_mb)]}
            if args.moc_ablation and o.uses_moc:
                setups["MOC off"] = ["--moc", "False"]
            if args.group_by_length:  # the other sampling than learn.py's for this format
                other = "random" if o.grouped else "group_by_length"
                setups[f"sampling {other}"] = ["--train_sampling_strategy", other]
            runs = {k: parsed(o, data, model, root / "run", args.steps + 2, v) for k, v in setups.items()}
            parts = {k: part_times(run, args.steps) for k, run in runs.items()}
            workers = parsed(o, data, model, root / "run", args.steps + 2, ["--dataloader_num_workers", "1"])
            trainer = {k: trainer_step_times(run) for k, run in [*runs.items(), ("dataloader_num_workers 1", workers)]}
            lines += report(fmt, o, len(build_rows(data, o)), parts, trainer)
            if "MOC off" in trainer:
                on, off = median_ms(trainer["as learn.py trains"]), median_ms(trainer["MOC off"])
                lines += [f"MOC on / MOC off, Trainer step: {on:.1f} / {off:.1f} ms = {on / max(off, 1e-9):.2f}", ""]
            print("\n".join(lines[-20:]), flush=True)
    print("\n".join(lines))


def build_rows(data: list[Path], o: LearnOptions):
    from litevlp_train.data import load_sets
    from litevlp_train.train import select_sets

    return select_sets(load_sets(data), o.train_sets)


if __name__ == "__main__":
    main()
