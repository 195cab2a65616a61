"""Fine-tuning with the transformers `Trainer`: one GPU, several (torchrun / accelerate, FSDP or DeepSpeed) and CPU
run this same code. Arguments are typed dataclasses parsed by `HfArgumentParser`; LiteVLP's recipe is the default
(AdamW 0.9/0.999, lr 2e-5, weight decay 0.01, 3 % warm-up, cosine, 4 epochs). A run that is killed resumes from its
last complete checkpoint when started again with the same OUT; checkpoints are native HF directories that
`litevlp:CHECKPOINT` and `InternVLForConditionalGeneration.from_pretrained` load.
"""

from __future__ import annotations

import os
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

from transformers import Trainer, TrainerCallback, TrainingArguments
from transformers.trainer_callback import PrinterCallback, ProgressCallback

from .data import ChatEncoder, Collator, ConversationDataset, DataError, load_sets
from .lora import DEFAULT_TARGETS as LORA_TARGETS
from .moc import DEFAULT_EPS, MOCConfig
from .model import LiteVLPForConditionalGeneration, freeze_vision, load_model
from .trained_on import CONFIG_KEY, TrainedOn


@dataclass
class ModelArguments:
    model: str = field(metadata={"help": "Local native InternVL checkpoint directory (nothing is downloaded)."})
    moc: bool = field(default=True, metadata={"help": "Multi-observation compression (--no_moc for the ablation)."})
    moc_eps: float = field(default=DEFAULT_EPS, metadata={"help": "Static-block threshold (L2, normalised)."})
    moc_scope: str = field(default="all", metadata={"help": "all (goal images take part) or observations."})
    freeze_vision: bool = field(default=True, metadata={"help": "Keep the ViT frozen (LiteVLP's recipe)."})
    attn_implementation: str | None = field(default=None, metadata={"help": "sdpa, flash_attention_2 or eager "
                                                                          "(default: transformers' choice)."})
    lora_r: int = field(default=0, metadata={"help": "LoRA rank on the LLM (0: full fine-tuning); needs peft."})
    lora_alpha: float = field(default=32.0, metadata={"help": "LoRA scaling numerator (scale = alpha / r)."})
    lora_targets: str = field(default=LORA_TARGETS, metadata={"help": "The LLM's linear layers that get adapters."})
    lora_dropout: float = field(default=0.0, metadata={"help": "Dropout on the adapters' input."})
    grounding_weight: float = field(default=0.0, metadata={
        "help": "Weight of the image-token grounding loss (litevlp_train.grounding: each observation token names the "
                "texture and shape of the object centred in it, from the data's obj_det rows); 0: off."})

    @property
    def moc_config(self) -> MOCConfig:
        return MOCConfig(self.moc, self.moc_eps, self.moc_scope)


@dataclass
class DataArguments:
    data: list[str] = field(metadata={"help": "Converted sets (`vimagen convert` outputs) to mix; several allowed."})
    max_tiles: int = field(default=1, metadata={"help": "1: each image is one 448 tile; >1: dynamic tiling."})
    max_seq_length: int | None = field(default=None, metadata={
        "help": "Longest sample in tokens, counted before MOC (default: the model's max_position_embeddings); a "
                "longer sample stops the run with its id (refused, never truncated)."})
    max_samples: int | None = field(default=None, metadata={"help": "Train on the first N samples only."})
    sets: list[str] | None = field(
        default=None, metadata={"help": "Keep only these sets of the data (e.g. d-inbc obj_loc obj_det); default all."}
    )
    cache_dir: str | None = field(default=None, metadata={"help": "Where `datasets` keeps its Arrow cache."})


@dataclass
class EvalArguments:
    """Evaluation during training (figures logged through Trainer.log; see litevlp_train.callbacks)."""

    eval_every: int = field(default=0, metadata={"help": "Every N steps (and at the end) measure; 0: never."})
    eval_tasks: list[str] | None = field(
        default=None, metadata={"help": "Closed-loop tasks (L1 seeds from --eval_first_seed); none: no closed loop."}
    )
    eval_episodes: int = field(default=3, metadata={"help": "Closed-loop episodes per task at each measurement."})
    eval_partition: str = field(default="L1", metadata={"help": "Partition of the closed-loop episodes."})
    eval_first_seed: int = field(default=200_000, metadata={"help": "First seed of the closed-loop episodes."})
    eval_format: str = field(default="d-inbc", metadata={"help": "Request format of the closed-loop episodes."})
    held_out: list[str] | None = field(
        default=None, metadata={"help": "Converted set(s) of other episodes: teacher-forced held-out figures."}
    )
    held_out_samples: int = field(default=64, metadata={"help": "Held-out samples used (spread over the set)."})
    time_budget_minutes: float | None = field(
        default=None, metadata={"help": "Stop training after this many minutes (the final model is written)."}
    )

    def __post_init__(self):
        if self.eval_every < 0 or self.eval_episodes < 1 or self.held_out_samples < 1:
            raise DataError("--eval_every must be >= 0, --eval_episodes and --held_out_samples >= 1")
        if self.time_budget_minutes is not None and not 0 < self.time_budget_minutes < 1e6:
            raise DataError(f"--time_budget_minutes must be a positive number (got {self.time_budget_minutes})")


@dataclass
class LiteVLPTrainingArguments(TrainingArguments):
    """TrainingArguments with LiteVLP's recipe as defaults."""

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


def log_console():
    """stdout as rich sees it, but a log file or a pipe gets whole lines (rich would wrap them at 80 columns)."""
    import sys

    from rich.console import Console

    from vimagen.cliutil import LOG_WIDTH

    return Console() if sys.stdout.isatty() else Console(width=LOG_WIDTH, soft_wrap=True)


class ProgressLine(TrainerCallback):
    """A rich progress bar with loss, learning rate, tokens/s and MOC's drop rate (the figures `LiteVLPTrainer.log`
    adds), on the main process."""

    def __init__(self, moc_enabled: bool = True):
        self.moc_enabled = moc_enabled
        self.progress = None
        self.task = None

    def on_train_begin(self, args, state, control, **kwargs):
        if not state.is_world_process_zero:
            return
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

        self.progress = Progress(
            TextColumn("[bold]train"),
            BarColumn(),
            TextColumn("{task.completed}/{task.total}"),
            TextColumn("{task.fields[line]}"),
            TimeElapsedColumn(),
            TimeRemainingColumn(),
            console=log_console(),
        )
        self.progress.start()
        self.task = self.progress.add_task("train", total=state.max_steps, completed=state.global_step, line="")

    def on_step_end(self, args, state, control, **kwargs):
        if self.progress is not None:
            self.progress.update(self.task, completed=state.global_step)

    def on_log(self, args, state, control, logs=None, **kwargs):
        if self.progress is None or not logs:
            return
        parts = [f"epoch {state.epoch or 0:.2f}"]
        if "loss" in logs:
            parts.append(f"loss {logs['loss']:.4f}")
        if "learning_rate" in logs:
            parts.append(f"lr {logs['learning_rate']:.2e}")
        if "tokens_per_second" in logs:
            parts.append(f"{logs['tokens_per_second']:,.0f} tok/s")
        if not self.moc_enabled:
            parts.append("MOC off")
        elif "moc_drop_rate" in logs:
            parts.append(f"MOC drop {logs['moc_drop_rate']:.1%}")
        if "train_loss" in logs:
            parts.append(f"train loss {logs['train_loss']:.4f}")
        parts += [f"{k[5:]} {v:.3g}" for k, v in logs.items() if k.startswith("eval_") and isinstance(v, float)]
        line = " · ".join(parts)
        self.progress.update(self.task, line=line)
        self.progress.console.print(f"[dim]{time.strftime('%H:%M:%S')}[/dim] step {state.global_step}: {line}")

    def on_train_end(self, args, state, control, **kwargs):
        if self.progress is not None:
            self.progress.stop()
            self.progress = None


class SaveProcessor(TrainerCallback):
    """Every checkpoint gets the image processor and processor_config.json next to the tokenizer, so that it is a
    complete native checkpoint by itself."""

    def __init__(self, encoder: ChatEncoder, record: TrainedOn | None = None):
        self.encoder = encoder
        self.record = record  # a LoRA run's (its adapter directories have no model config.json)

    def on_save(self, args, state, control, **kwargs):
        if state.is_world_process_zero:
            from .tiny import save_processor

            ckpt = Path(args.output_dir) / f"checkpoint-{state.global_step}"
            if ckpt.is_dir():
                enc = self.encoder
                save_processor(ckpt, enc.tokenizer, enc.image_processor, enc.image_seq_length)
                if self.record is not None:
                    self.record.write(ckpt)


class LiteVLPTrainer(Trainer):
    """The Trainer, resuming through `from_pretrained`: transformers 5 writes checkpoints with its own key renaming
    (model.language_model.model.*), which the Trainer's plain `load_state_dict` on resume does not undo, so the
    weights of a resumed run would silently stay those it started with."""

    def _load_from_checkpoint(self, resume_from_checkpoint: str, model=None) -> None:
        if self.is_fsdp_enabled or self.is_deepspeed_enabled or is_lora(model if model is not None else self.model):
            return super()._load_from_checkpoint(resume_from_checkpoint, model)  # peft: load_adapter
        target = unwrap(model if model is not None else self.model)
        dtype = next(target.parameters()).dtype
        loaded = type(target).from_pretrained(resume_from_checkpoint, dtype=dtype)
        target.load_state_dict(loaded.state_dict(), strict=True)


    def log(self, logs: dict[str, float], start_time: float | None = None) -> None:
        """Adds, since the last log: `tokens_per_second` (real tokens the LLM saw, after MOC, all processes),
        `moc_drop_rate` (image tokens MOC dropped / image tokens), `moc_image_tokens` and `moc_kept_image_tokens`,
        so that every `--report_to` integration (tensorboard, wandb, ...) gets them as train/<name>."""
        stats = getattr(unwrap(self.model), "moc_stats", None)
        if stats is not None:
            logs.update(self._figures(stats))
        grounding = getattr(unwrap(self.model), "grounding_stats", None)
        if grounding and grounding["batches"]:  # the mean since the last log
            logs["grounding_loss"] = round(grounding["loss_sum"] / grounding["batches"], 4)
            grounding.update(loss_sum=0.0, batches=0)
        super().log(logs, start_time)

    def _figures(self, stats: dict) -> dict[str, float]:
        now = time.perf_counter()
        counts = [stats["tokens"], stats["image_tokens"], stats["kept_tokens"]]
        since, before = getattr(self, "_figures_since", (None, [0, 0, 0]))
        self._figures_since = (now, counts)
        delta = [a - b for a, b in zip(counts, before)]
        if self.args.world_size > 1:
            import torch

            delta = self.accelerator.reduce(torch.tensor(delta, device=self.args.device), reduction="sum").tolist()
        tokens, image, kept = delta
        out: dict[str, float] = {}
        if tokens and since is not None:
            out["tokens_per_second"] = round(tokens / max(now - since, 1e-9), 2)
        if image:
            out.update(moc_drop_rate=round(1 - kept / image, 4), moc_image_tokens=image, moc_kept_image_tokens=kept)
        return out

    def _get_train_sampler(self, train_dataset=None):
        """`group_by_length` groups by the lengths the dataset computes from its text and image counts (its items
        are `Encoded` records, which the Trainer cannot measure itself)."""
        dataset = train_dataset if train_dataset is not None else self.train_dataset
        if self.args.train_sampling_strategy == "group_by_length" and hasattr(dataset, "lengths"):
            from transformers.trainer_pt_utils import LengthGroupedSampler

            return LengthGroupedSampler(
                self.args.train_batch_size * self.args.gradient_accumulation_steps, lengths=dataset.lengths()
            )
        return super()._get_train_sampler(train_dataset)


class StartClock(TrainerCallback):
    """Marks the start of training for the first tokens/s figure."""

    def __init__(self, trainer: LiteVLPTrainer):
        self.trainer = trainer

    def on_train_begin(self, args, state, control, **kwargs):
        stats = getattr(unwrap(self.trainer.model), "moc_stats", None)
        if stats is not None:
            self.trainer._figures_since = (time.perf_counter(), [stats["tokens"], stats["image_tokens"],
                                                                 stats["kept_tokens"]])


def unwrap(model):
    return getattr(model, "module", model)


def is_lora(model) -> bool:
    return hasattr(unwrap(model), "peft_config")


def last_checkpoint(out: Path) -> str | None:
    """The newest checkpoint-N of `out` whose trainer_state.json exists (saved last, so the checkpoint is whole)."""
    if not out.is_dir():
        return None
    done = [
        p for p in out.glob("checkpoint-*") if p.name.split("-")[-1].isdigit() and (p / "trainer_state.json").exists()
    ]
    return str(max(done, key=lambda p: int(p.name.split("-")[-1]))) if done else None


def build(model_args: ModelArguments, data_args: DataArguments, training_args: TrainingArguments,
          eval_args: EvalArguments | None = None):
    """The model, encoder, dataset and collator of a run (shared by `train` and the benchmarks)."""
    rows = load_sets(data_args.data, cache_dir=data_args.cache_dir)  # bad data fails before the model loads
    # float32 master weights; --bf16 trains under autocast
    model = load_model(model_args.model, attn_implementation=model_args.attn_implementation)
    if model_args.freeze_vision:
        freeze_vision(model)
    encoder = ChatEncoder.from_pretrained(model_args.model, data_args.max_tiles, data_args.max_seq_length)
    # Every checkpoint's config.json says what the model learned and how it saw images (the litevlp: policy's
    # request defaults, MOC and tiles; export-serving's processor config).
    record = TrainedOn.from_sets(data_args.data).with_images(model_args.moc_config, data_args.max_tiles,
                                                             encoder.image_processor)
    setattr(model.config, CONFIG_KEY, record.to_dict())
    index = None
    if model_args.grounding_weight < 0:
        raise DataError(f"--grounding_weight must be >= 0 (got {model_args.grounding_weight})")
    if model_args.grounding_weight > 0:
        from .grounding import BoxIndex

        if data_args.max_tiles != 1:
            raise DataError("--grounding_weight needs --max_tiles 1 (its targets are one tile's token grid)")
        index = BoxIndex.from_rows(rows)  # before --sets: obj_det describes the frames whether trained on or not
        if not index:
            raise DataError("--grounding_weight needs obj_det rows in --data (convert the episodes with --format "
                            "aux-b and add that set)")
        model.add_grounding_head(index.textures, index.shapes, model_args.grounding_weight)
    if data_args.sets:
        rows = select_sets(rows, data_args.sets)
    if data_args.max_samples is not None:
        rows = rows.select(range(min(data_args.max_samples, len(rows))))
    collator = make_collator(model, encoder, model_args.moc_config)
    if model_args.lora_r:
        from transformers import set_seed

        from .lora import apply_lora

        set_seed(training_args.seed)  # the adapters' random init: the same run again starts from the same weights
        model = apply_lora(model, model_args.lora_r, model_args.lora_alpha, model_args.lora_targets,
                           model_args.lora_dropout)
    return model, encoder, ConversationDataset(rows, encoder, index), collator


def select_sets(rows, sets: list[str]):
    """The rows of the named sets (the `set` column: d-inbc, litevlp-m, obj_loc, ...). Raises DataError for a name the
    data does not hold."""
    present = set(rows.unique("set"))
    unknown = sorted(set(sets) - present)
    if unknown:
        raise DataError(f"--sets {','.join(unknown)} not in the data (it holds {', '.join(sorted(present))})")
    wanted = set(sets)
    return rows.filter(lambda name: name in wanted, input_columns="set")


def make_collator(model: LiteVLPForConditionalGeneration, encoder: ChatEncoder, config: MOCConfig, side="right"):
    return Collator(
        encoder.tokenizer.pad_token_id, encoder.context_id, model.moc_block, config, encoder.image_seq_length, side
    )


def eval_callback(eval_args: EvalArguments, model, encoder: ChatEncoder, model_args: ModelArguments,
                  data_args: DataArguments):
    """The evaluation-during-training callback the options ask for (None when they ask for none)."""
    if not eval_args.eval_every or not (eval_args.eval_tasks or eval_args.held_out):
        return None
    from .callbacks import ClosedLoop, EvalDuringTraining, HeldOutMetrics

    held_out = None
    if eval_args.held_out:
        rows = load_sets(eval_args.held_out)
        if data_args.sets:  # the held-out figures are over the sets trained on, where the held-out data has them
            shared = sorted(set(data_args.sets) & set(rows.unique("set")))
            if shared:
                rows = select_sets(rows, shared)
        step = max(1, len(rows) // eval_args.held_out_samples)
        view = ConversationDataset(rows.select(range(0, len(rows), step)[: eval_args.held_out_samples]), encoder)
        held_out = HeldOutMetrics([view[i] for i in range(len(view))], make_collator(model, encoder,
                                  model_args.moc_config), encoder)
    loop = None
    if eval_args.eval_tasks:
        tasks = [t for item in eval_args.eval_tasks for t in item.split(",") if t]
        loop = ClosedLoop(encoder, tasks, eval_args.eval_episodes, eval_args.eval_partition,
                          eval_args.eval_first_seed, eval_args.eval_format)
    return EvalDuringTraining(eval_args.eval_every, held_out, loop)


def train(model_args: ModelArguments, data_args: DataArguments, training_args: TrainingArguments,
          eval_args: EvalArguments | None = None) -> Path:
    """Train (resuming from OUT's last checkpoint if there is one) and write the final model to OUT."""
    out = Path(training_args.output_dir)
    if training_args.n_gpu > 1:
        # torch.nn.DataParallel would split pixel_values and the MOC masks apart from the samples they belong to.
        raise DataError(
            f"{training_args.n_gpu} GPUs in one process; launch one process per GPU: "
            f"torchrun --nproc_per_node {training_args.n_gpu} -m litevlp_train.cli train ... (or accelerate launch)"
        )
    model, encoder, dataset, collator = build(model_args, data_args, training_args)
    # transformers 5.27 reads activation_checkpointing(_kwargs); gradient_checkpointing(_kwargs) are its deprecated
    # aliases, copied only in TrainingArguments.__post_init__, so setting the old name here would be ignored.
    name = "activation_checkpointing" if hasattr(training_args, "activation_checkpointing") \
        else "gradient_checkpointing"
    if getattr(training_args, name) and not getattr(training_args, f"{name}_kwargs"):
        setattr(training_args, f"{name}_kwargs", {"use_reentrant": False})  # non-reentrant: frozen ViT, autocast
    trainer = LiteVLPTrainer(
        model=model,
        args=training_args,
        train_dataset=dataset,
        data_collator=collator,
        processing_class=encoder.tokenizer,
        callbacks=[SaveProcessor(encoder, trained_on(model) if is_lora(model) else None)],
    )
    trainer.remove_callback(PrinterCallback)
    trainer.remove_callback(ProgressCallback)
    trainer.add_callback(StartClock(trainer))
    trainer.add_callback(ProgressLine(model_args.moc))
    eval_args = eval_args or EvalArguments()
    during = eval_callback(eval_args, model, encoder, model_args, data_args)
    if during is not None:
        trainer.add_callback(during.attach(trainer))
    if eval_args.time_budget_minutes is not None:
        from .callbacks import TimeBudget

        trainer.add_callback(TimeBudget(eval_args.time_budget_minutes))
    trainer.train(resume_from_checkpoint=last_checkpoint(out))
    save_final(trainer, encoder, out)
    return out


def save_final(trainer: Trainer, encoder: ChatEncoder, out: Path) -> None:
    """The final model into OUT itself, written to a temporary directory first, then moved file by file. Every
    process calls it (FSDP and DeepSpeed gather the weights); the main one writes."""
    from transformers.trainer_callback import ExportableState

    from .tiny import save_processor

    tmp = out / ".final.tmp"
    if trainer.is_world_process_zero():
        shutil.rmtree(tmp, ignore_errors=True)
    trainer.save_model(str(tmp))
    if not trainer.is_world_process_zero():
        return
    save_processor(tmp, encoder.tokenizer, encoder.image_processor, encoder.image_seq_length)
    for cb in trainer.callback_handler.callbacks:  # the time budget's clock as it ends (checkpoints hold earlier ones)
        if isinstance(cb, ExportableState):
            trainer.state.stateful_callbacks[type(cb).__name__] = cb.state()
    trainer.state.save_to_json(str(tmp / "trainer_state.json"))  # the whole log history: the learning curve
    if is_lora(trainer.model):
        trained_on(trainer.model).write(tmp)
    for path in tmp.iterdir():
        os.replace(path, out / path.name)
    tmp.rmdir()


def trained_on(model) -> TrainedOn:
    return TrainedOn.from_dict(getattr(unwrap(model).config, CONFIG_KEY))


def parse(argv: list[str]) -> tuple[ModelArguments, DataArguments, LiteVLPTrainingArguments, EvalArguments]:
    from transformers import HfArgumentParser

    parser = HfArgumentParser((ModelArguments, DataArguments, LiteVLPTrainingArguments, EvalArguments))
    return parser.parse_args_into_dataclasses(args=argv)
