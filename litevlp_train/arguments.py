"""The options of `litevlp-train train`: one typed dataclass per concern (model, data, training, evaluation during
training), parsed once by `HfArgumentParser`, as transformers' examples do.

Every option is written as `TrainingArguments` writes its own: `--max_tiles 2`, `--moc False` or `--no_moc`,
`--freeze_vision False`. HfArgumentParser also takes the dashed spelling (`--max-tiles`, `--no-moc`), so commands
written for the earlier options still run. `--data`, `--sets`, `--eval_tasks` and `--held_out` take several values,
after one flag or by repeating it (`--data A B` = `--data A --data B`). Each dataclass checks its own values when it
is made, so a run that cannot start is refused before anything is loaded or written.
"""

from __future__ import annotations

import contextlib
import io
from dataclasses import dataclass, field, fields
from typing import NamedTuple

from transformers import HfArgumentParser, TrainingArguments

from vimagen.cliutil import UsageError

from .constants import DEFAULT_EPS
from .lora import DEFAULT_TARGETS as LORA_TARGETS
from .moc import SCOPES, MOCConfig

SEVERAL = "extend"  # argparse's action for a list option given once with several values or repeated


@dataclass
class ModelArguments:
    model: str = field(metadata={"help": "Local native InternVL checkpoint directory (nothing is downloaded)."})
    moc: bool = field(default=True, metadata={"help": "Multi-observation compression (--no_moc for the ablation)."})
    moc_eps: float = field(default=DEFAULT_EPS, metadata={"help": "Static-block threshold (L2, normalised)."})
    moc_scope: str = field(default="all", metadata={"help": "all (goal images take part) or observations."})
    freeze_vision: bool = field(default=True, metadata={"help": "Keep the ViT frozen (LiteVLP's recipe)."})
    attn_implementation: str | None = field(default=None, metadata={"help": "sdpa, flash_attention_2 or eager "
                                                                          "(default: transformers' choice)."})
    lora_r: int = field(default=0, metadata={"help": "LoRA rank on the LLM (0: full fine-tuning); needs peft. The "
                                                     "projector and MOC's length embedding train in full."})
    lora_alpha: float = field(default=32.0, metadata={"help": "LoRA scaling numerator (scale = alpha / r)."})
    lora_targets: str = field(default=LORA_TARGETS, metadata={"help": "Comma list of the LLM's linear layers that "
                                                                      "get adapters."})
    lora_dropout: float = field(default=0.0, metadata={"help": "Dropout on the adapters' input."})
    grounding_weight: float = field(default=0.0, metadata={
        "help": "Weight of the image-token grounding loss (litevlp_train.grounding: each observation token names the "
                "texture and shape of the object centred in it, from the data's obj_det rows); 0: off."})

    def __post_init__(self):
        if not self.moc_eps >= 0:
            raise UsageError(f"--moc_eps must be >= 0 (got {self.moc_eps})")
        if self.moc_scope not in SCOPES:
            raise UsageError(f"--moc_scope must be {' or '.join(SCOPES)} (got {self.moc_scope!r})")
        if self.lora_r < 0:
            raise UsageError(f"--lora_r must be >= 0 (got {self.lora_r}); 0 trains every weight")
        if not self.grounding_weight >= 0:
            raise UsageError(f"--grounding_weight must be >= 0 (got {self.grounding_weight})")
        if self.lora_r and not self.freeze_vision:
            raise UsageError("--freeze_vision False with --lora_r: LoRA adapts the LLM and keeps the ViT frozen; "
                             "train the ViT with full fine-tuning (--lora_r 0), or drop --freeze_vision False")

    @property
    def moc_config(self) -> MOCConfig:
        return MOCConfig(self.moc, self.moc_eps, self.moc_scope)


@dataclass
class DataArguments:
    data: list[str] = field(metadata={"help": "Converted sets (`vimagen convert` outputs) to mix; several allowed.",
                                      "action": SEVERAL})
    max_tiles: int = field(default=1, metadata={"help": "1: each image is one 448 tile; >1: dynamic tiling."})
    max_seq_length: int | None = field(default=None, metadata={
        "help": "Longest sample in tokens, counted before MOC (default: the model's max_position_embeddings); a "
                "longer sample stops the run with its id (refused, never truncated)."})
    max_samples: int | None = field(default=None, metadata={"help": "Train on the first N samples only."})
    sets: list[str] | None = field(default=None, metadata={
        "help": "Keep only these sets of the data (e.g. d-inbc obj_loc obj_det); default all.", "action": SEVERAL})
    cache_dir: str | None = field(default=None, metadata={"help": "Where `datasets` keeps its Arrow cache."})
    image_cache_mb: float = field(default=0.0, metadata={
        "help": "Keep the processed tiles of up to this many MB of images in memory (each frame is decoded and "
                "processed once, not at every use; with --dataloader_num_workers N, N caches of this size); 0: off."})

    def __post_init__(self):
        if self.image_cache_mb < 0:
            raise UsageError(f"--image_cache_mb must be >= 0 (got {self.image_cache_mb})")
        if self.max_tiles < 1:
            raise UsageError(f"--max_tiles must be at least 1 (got {self.max_tiles})")
        if self.max_samples is not None and self.max_samples < 1:
            raise UsageError(f"--max_samples must be at least 1 (got {self.max_samples})")


@dataclass
class EvalArguments:
    """Evaluation during training (figures logged through Trainer.log; see litevlp_train.callbacks)."""

    eval_every: int = field(default=0, metadata={"help": "Every N steps (and at the end) measure; 0: never."})
    eval_tasks: list[str] | None = field(default=None, metadata={
        "help": "Closed-loop tasks (L1 seeds from --eval_first_seed); none: no closed loop.", "action": SEVERAL})
    eval_episodes: int = field(default=3, metadata={"help": "Closed-loop episodes per task at each measurement."})
    eval_partition: str = field(default="L1", metadata={"help": "Partition of the closed-loop episodes."})
    eval_first_seed: int = field(default=200_000, metadata={"help": "First seed of the closed-loop episodes."})
    eval_format: str = field(default="d-inbc", metadata={"help": "Request format of the closed-loop episodes."})
    held_out: list[str] | None = field(default=None, metadata={
        "help": "Converted set(s) of other episodes: teacher-forced held-out figures.", "action": SEVERAL})
    held_out_samples: int = field(default=64, metadata={"help": "Held-out samples used (spread over the set)."})
    time_budget_minutes: float | None = field(
        default=None, metadata={"help": "Stop training after this many minutes (the final model is written)."}
    )
    fit_schedule_to_budget: bool = field(default=False, metadata={
        "help": "With --time_budget_minutes: end the learning-rate schedule at the step the budget is projected to "
                "end at (projected from the step rate, again each tenth of the budget), where --max_steps lies "
                "beyond it, and stop there; the schedule then decays in full however fast this machine is."})

    def __post_init__(self):
        if self.eval_every < 0 or self.eval_episodes < 1 or self.held_out_samples < 1:
            raise UsageError("--eval_every must be >= 0, --eval_episodes and --held_out_samples >= 1")
        if self.time_budget_minutes is not None and not 0 < self.time_budget_minutes < 1e6:
            raise UsageError(f"--time_budget_minutes must be a positive number (got {self.time_budget_minutes})")
        if self.fit_schedule_to_budget and self.time_budget_minutes is None:
            raise UsageError("--fit_schedule_to_budget fits the schedule to --time_budget_minutes; give both")

    @property
    def tasks(self) -> list[str]:
        """The closed-loop tasks, given as several values or comma lists."""
        return [t for item in self.eval_tasks or () for t in item.split(",") if t]


@dataclass
class LiteVLPTrainingArguments(TrainingArguments):
    """TrainingArguments with LiteVLP's recipe as defaults, and `--out` for the output directory."""

    output_dir: str | None = field(default=None, metadata={
        "help": "Output directory: checkpoints and the final model. The same command again resumes from its last "
                "checkpoint.", "aliases": ["--out"], "required": True})
    learning_rate: float = 2e-5
    weight_decay: float = 0.01
    adam_beta1: float = 0.9
    adam_beta2: float = 0.999
    warmup_steps: float = 0.03  # below 1: a ratio of the training steps
    lr_scheduler_type: str = "cosine"
    num_train_epochs: float = 4.0
    logging_steps: float = 10
    save_steps: float = 500
    save_total_limit: int | None = 2
    remove_unused_columns: bool = False  # the collator's fields (pixel_values, moc_*) reach the model
    disable_tqdm: bool = True  # the rich progress line replaces tqdm

    def __post_init__(self):
        if self.max_steps == 0 or self.max_steps < -1:
            raise UsageError(f"--max_steps must be at least 1, or -1 for --num_train_epochs (got {self.max_steps})")
        if self.num_train_epochs <= 0 and self.max_steps == -1:
            raise UsageError(f"--num_train_epochs must be > 0 (got {self.num_train_epochs})")
        super().__post_init__()


class RunArguments(NamedTuple):
    """A run's options, in the order `train.train` and `outputs.claim_output` take them."""

    model: ModelArguments
    data: DataArguments
    training: LiteVLPTrainingArguments
    eval: EvalArguments


CONCERNS = (ModelArguments, DataArguments, LiteVLPTrainingArguments, EvalArguments)
# transformers' schedules whose decay ends at a step (their num_training_steps), which --fit_schedule_to_budget moves
FITTED_SCHEDULES = ("linear", "cosine", "cosine_with_restarts", "polynomial", "cosine_with_min_lr")


def parse(argv: list[str]) -> RunArguments:
    """The run's options from a command line. Raises UsageError in one line (argparse's own error would print the
    whole usage and exit)."""
    said = io.StringIO()
    try:
        with contextlib.redirect_stderr(said):
            *parsed, unknown = HfArgumentParser(CONCERNS).parse_args_into_dataclasses(
                args=argv, return_remaining_strings=True, look_for_args_file=False)
    except SystemExit:
        lines = [ln for ln in said.getvalue().splitlines() if ln.strip()]
        raise UsageError((lines[-1].split(" error: ", 1)[-1] if lines else "bad arguments")
                         + "; see litevlp-train train --help") from None
    if unknown:
        raise UsageError(f"unknown option(s) {' '.join(unknown)}: neither litevlp-train's nor a TrainingArguments "
                         "option; see litevlp-train train --help")
    args = RunArguments(*parsed)
    if args.eval.fit_schedule_to_budget and args.training.lr_scheduler_type not in FITTED_SCHEDULES:
        raise UsageError(f"--fit_schedule_to_budget needs a schedule that decays to an end step (one of "
                         f"{', '.join(FITTED_SCHEDULES)}; got --lr_scheduler_type {args.training.lr_scheduler_type})")
    return args


def help_text(prog: str = "litevlp-train train") -> str:
    """The options of this package (model, data, evaluation, --out) and LiteVLP's training defaults; the other
    `TrainingArguments` options are transformers' own."""
    parser = HfArgumentParser((ModelArguments, DataArguments, EvalArguments), prog=prog, description=(
        "Fine-tune a native InternVL checkpoint on converted sets with MOC (LiteVLP's recipe by default)."))
    out = next(f for f in fields(LiteVLPTrainingArguments) if f.name == "output_dir")
    parser.add_argument("--output_dir", *out.metadata["aliases"], required=True, help=out.metadata["help"])
    recipe = [f"--{f.name} {f.default}" for f in fields(LiteVLPTrainingArguments)
              if f.name in LiteVLPTrainingArguments.__annotations__ and f.name != "output_dir"]
    parser.epilog = ("Any transformers TrainingArguments option may follow (e.g. --num_train_epochs 1 "
                     "--per_device_train_batch_size 4 --bf16 True --gradient_checkpointing True); the defaults this "
                     f"package sets (LiteVLP's recipe): {', '.join(recipe)}.")
    return parser.format_help()
