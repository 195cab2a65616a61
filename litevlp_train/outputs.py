"""What `litevlp-train train` may write into its --out: the rules `vimagen generate` and `convert` obey.

The output is new (absent or empty), or a run of this trainer with the same options, recognised by `RUN_FILE`
(written before the first step; "complete" once the final model is in place). Refused before anything is written:
an --out that is the --model, a --data conversion or the dataset it was converted from (or lies inside one, or
holds one); a directory holding anything the trainer does not write (a user's config.json, notes.txt); a run made
with other options, naming what differs. A finished run given the same command again is not trained or rewritten.
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import asdict, dataclass
from pathlib import Path

from converters.episodes import ConvertError
from converters.meta import ConversionMeta
from vimagen.cliutil import UsageError, check_apart, check_out_path, real_path
from vimagen.generation.manifest import differences
from vimagen.writers import TEMP_NAME, write_json_atomic

RUN_FILE = "litevlp_run.json"
FINAL_STAGING = "final"  # save_final writes the final model under writers.temp_name(OUT / FINAL_STAGING) first
KIND = "litevlp-train"
# The TrainingArguments that decide the trained weights (logging, saving and device placement do not).
RESULT_FIELDS = (
    "learning_rate", "weight_decay", "adam_beta1", "adam_beta2", "adam_epsilon", "max_grad_norm", "optim",
    "num_train_epochs", "max_steps", "lr_scheduler_type", "warmup_steps", "per_device_train_batch_size",
    "gradient_accumulation_steps", "seed", "data_seed", "bf16", "fp16", "label_smoothing_factor",
)
# What the Trainer and save_final write into OUT: checkpoints, the final native checkpoint's files, temporaries.
OURS = re.compile(
    r"checkpoint-\d+|\.final\.tmp|runs|"  # .final.tmp: the staging name of runs before writers.temp_name
    r"(config|generation_config|preprocessor_config|processor_config|tokenizer_config|special_tokens_map|"
    r"added_tokens|vocab|chat_template|trainer_state)\.json|model(-\d+-of-\d+)?\.safetensors|model\.safetensors\.index\.json|"
    r"tokenizer\.json|tokenizer\.model|merges\.txt|chat_template\.jinja|training_args\.bin"
)


@dataclass
class RunOutput:
    path: Path
    options: dict
    complete: bool = False


def run_options(model_args, data_args, training_args, fit_schedule: bool = False) -> dict:
    """Every option that decides the trained model, paths resolved. `fit_schedule` (--fit_schedule_to_budget) is
    recorded only when on, and the sampler (--train_sampling_strategy: the training order) only when not the
    Trainer's random one, so runs recorded before them resume."""
    model = {**asdict(model_args), "model": str(real_path(Path(model_args.model), "--model"))}
    data = {**asdict(data_args), "data": [str(real_path(Path(d), "--data")) for d in data_args.data]}
    data.pop("cache_dir", None)
    training = {name: getattr(training_args, name) for name in RESULT_FIELDS if hasattr(training_args, name)}
    if fit_schedule:
        training["fit_schedule_to_budget"] = True
    if getattr(training_args, "train_sampling_strategy", "random") != "random":
        training["train_sampling_strategy"] = training_args.train_sampling_strategy
    return json.loads(json.dumps({"model": model, "data": data, "training": training}, default=str))


def _inputs(model_args, data_args) -> list[Path]:
    """The model, each conversion and the dataset each was converted from (its meta.json's source)."""
    paths = [Path(model_args.model)]
    for d in map(Path, data_args.data):
        paths.append(d)
        try:
            meta = ConversionMeta.read(d)
        except ConvertError:
            meta = None
        source = meta.source.get("path") if meta is not None else None
        if source and Path(source).exists():
            paths.append(Path(source))
    return paths


def _our_temporary(name: str) -> bool:
    """The run record's temporary, or the final model's staging directory (writers.temp_name's names)."""
    match = TEMP_NAME.fullmatch(name)
    return match is not None and match["name"] in (RUN_FILE, FINAL_STAGING)


def _main_process() -> bool:
    return int(os.environ.get("RANK", "0")) == 0


def claim_output(model_args, data_args, training_args, fit_schedule: bool = False) -> RunOutput:
    """Check --out against the rules above (UsageError, one line) and record this run's options in it."""
    from .data import conversation_shards
    from .model import check_native

    for d in data_args.data:  # DataError: what --data is not comes first
        conversation_shards(d)
    check_native(model_args.model)
    out = Path(training_args.output_dir)
    check_out_path(out)
    check_apart(out, _inputs(model_args, data_args))
    options = run_options(model_args, data_args, training_args, fit_schedule)
    entries = sorted(out.iterdir()) if out.is_dir() else []
    record = out / RUN_FILE
    old = None
    if record.exists():
        try:
            old = json.loads(record.read_text())
        except (OSError, ValueError):
            old = None
        if not isinstance(old, dict) or old.get("kind") != KIND:
            raise UsageError(f"--out {out}: {RUN_FILE} is not a litevlp-train record; choose another --out")
        why = differences(old.get("options") or {}, options)
        if why:
            raise UsageError(f"--out {out} holds a run with other options ({'; '.join(why)}); resume it with its "
                             "own command, choose another --out, or remove it")
    foreign = [p for p in entries if p.name != RUN_FILE and not _our_temporary(p.name)
               and (old is None or p.is_symlink() or not OURS.fullmatch(p.name))]
    if foreign:
        what = "directory" if foreign[0].is_dir() else "file"
        more = f" (and {len(foreign) - 1} more)" if len(foreign) > 1 else ""
        raise UsageError(f"--out {out} holds {foreign[0].name}, a {what} litevlp-train did not write{more}; "
                         "choose another --out (absent or empty)")
    run = RunOutput(out, options, bool(old and old.get("complete")))
    if old is None and _main_process():
        out.mkdir(parents=True, exist_ok=True)
        write_json_atomic(record, {"kind": KIND, "options": options, "complete": False})
    return run


def finish_output(run: RunOutput) -> None:
    """Mark the run complete once its final model is in OUT."""
    if _main_process():
        write_json_atomic(run.path / RUN_FILE, {"kind": KIND, "options": run.options, "complete": True})
