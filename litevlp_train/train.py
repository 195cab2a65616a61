"""Fine-tuning with the transformers `Trainer`: one GPU, several (torchrun / accelerate, FSDP or DeepSpeed) and CPU
run this same code. Arguments are the typed dataclasses of `arguments.py`, parsed once by `HfArgumentParser`;
LiteVLP's recipe is the default (AdamW 0.9/0.999, lr 2e-5, weight decay 0.01, 3 % warm-up, cosine, 4 epochs). A run
that is killed resumes from its last complete checkpoint when started again with the same OUT; checkpoints are
native HF directories that `litevlp:CHECKPOINT` and `InternVLForConditionalGeneration.from_pretrained` load. What a
run measures and logs is in `callbacks.py`.
"""

from __future__ import annotations

import os
import shutil
import time
from pathlib import Path

from transformers import Trainer, TrainingArguments
from transformers.trainer_callback import PrinterCallback, ProgressCallback

from vimagen.writers import temp_name

from .arguments import DataArguments, EvalArguments, ModelArguments
from .callbacks import (
    ClosedLoop,
    EvalDuringTraining,
    HeldOutMetrics,
    ProgressLine,
    SaveProcessor,
    StartClock,
    TimeBudget,
)
from .data import ChatEncoder, ConversationDataset, DataError, conversation_shards, load_sets, make_collator
from .model import freeze_vision, load_model
from .outputs import FINAL_STAGING
from .trained_on import CONFIG_KEY, TrainedOn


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

    def start_figures(self) -> None:
        """Count the first tokens/s figure from now: called when training begins (`callbacks.StartClock`), so the
        time spent building the model and the data is not counted."""
        stats = getattr(unwrap(self.model), "moc_stats", None)
        if stats is not None:
            self._figures_since = (time.perf_counter(), [stats["tokens"], stats["image_tokens"], stats["kept_tokens"]])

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
    """The model, encoder, dataset and collator of a run (shared by `train` and the benchmarks). What the data can
    refuse is refused before the model loads."""
    rows = load_sets(data_args.data, cache_dir=data_args.cache_dir)
    index = grounding_index(rows, model_args.grounding_weight, data_args.max_tiles)  # before --sets (see there)
    if data_args.sets:
        rows = select_sets(rows, data_args.sets)
    if data_args.max_samples is not None:
        rows = rows.select(range(min(data_args.max_samples, len(rows))))
    if model_args.lora_r:
        from .lora import require_peft

        require_peft()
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
    if index is not None:
        model.add_grounding_head(index.textures, index.shapes, model_args.grounding_weight)
    collator = make_collator(model, encoder, model_args.moc_config)
    if model_args.lora_r:
        from transformers import set_seed

        from .lora import apply_lora

        set_seed(training_args.seed)  # the adapters' random init: the same run again starts from the same weights
        model = apply_lora(model, model_args.lora_r, model_args.lora_alpha, model_args.lora_targets,
                           model_args.lora_dropout)
    return model, encoder, ConversationDataset(rows, encoder, index, data_args.image_cache_mb), collator


def grounding_index(rows, weight: float, max_tiles: int):
    """The obj_det boxes the grounding loss learns from, or None with --grounding_weight 0. Read from every row, not
    only those of --sets: obj_det describes the frames whether it is trained on or not. Raises DataError."""
    if not weight:
        return None
    from .grounding import BoxIndex

    if max_tiles != 1:
        raise DataError("--grounding_weight needs --max_tiles 1 (its targets are one tile's token grid)")
    index = BoxIndex.from_rows(rows)
    if not index:
        raise DataError("--grounding_weight needs obj_det rows in --data (convert the episodes with --format "
                        "aux-b and add that set)")
    return index


def select_sets(rows, sets: list[str]):
    """The rows of the named sets (the `set` column: d-inbc, litevlp-m, obj_loc, ...). Raises DataError for a name the
    data does not hold."""
    present = set(rows.unique("set"))
    unknown = sorted(set(sets) - present)
    if unknown:
        raise DataError(f"--sets {','.join(unknown)} not in the data (it holds {', '.join(sorted(present))})")
    wanted = set(sets)
    return rows.filter(lambda name: name in wanted, input_columns="set")


def eval_callback(eval_args: EvalArguments, model, encoder: ChatEncoder, model_args: ModelArguments,
                  data_args: DataArguments):
    """The evaluation-during-training callback the options ask for (None when they ask for none)."""
    if not eval_args.eval_every or not (eval_args.eval_tasks or eval_args.held_out):
        return None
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
        loop = ClosedLoop(encoder, eval_args.tasks, eval_args.eval_episodes, eval_args.eval_partition,
                          eval_args.eval_first_seed, eval_args.eval_format)
    return EvalDuringTraining(eval_args.eval_every, held_out, loop)


def check_eval(eval_args: EvalArguments) -> None:
    """What the evaluation during training reads, refused before the model loads (as --data is), not at the first
    measurement: the --held_out sets (DataError), the --eval_tasks of --eval_partition and --eval_format (ValueError)."""
    for directory in eval_args.held_out or ():
        conversation_shards(directory)
    if eval_args.eval_tasks:
        from vimagen.evaluation.loop import EvalOptions
        from vimagen.sim.episode import check_task

        EvalOptions(format=eval_args.eval_format)
        for task in eval_args.tasks:
            check_task(task, eval_args.eval_partition)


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
    eval_args = eval_args or EvalArguments()
    check_eval(eval_args)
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
    during = eval_callback(eval_args, model, encoder, model_args, data_args)
    if during is not None:
        trainer.add_callback(during.attach(trainer))
    if eval_args.time_budget_minutes is not None:
        trainer.add_callback(TimeBudget(eval_args.time_budget_minutes, fit=eval_args.fit_schedule_to_budget))
    trainer.train(resume_from_checkpoint=last_checkpoint(out))
    save_final(trainer, encoder, out)
    return out


def save_final(trainer: Trainer, encoder: ChatEncoder, out: Path) -> None:
    """The final model into OUT itself. It is written first to a hidden staging directory in OUT named by the house's
    rule (`writers.temp_name`: the main process's own, removed if anything fails), then moved in file by file: OUT
    holds the run's checkpoints and record, which renaming a directory onto it would replace. The run counts as
    finished only once `outputs.finish_output` marks it. Every process calls this (FSDP and DeepSpeed gather the
    weights) with the main process's staging name; the main one writes."""
    from accelerate.utils import broadcast_object_list
    from transformers.trainer_callback import ExportableState

    from .processor import save_processor

    main = trainer.is_world_process_zero()
    if main:  # what a killed run left: only this trainer writes into OUT
        for stale in [*out.glob(f".{FINAL_STAGING}.tmp-*"), out / ".final.tmp"]:
            shutil.rmtree(stale, ignore_errors=True)
    tmp = Path(broadcast_object_list([str(temp_name(out / FINAL_STAGING))], from_process=0)[0])
    try:
        trainer.save_model(str(tmp))
        if not main:
            return
        save_processor(tmp, encoder.tokenizer, encoder.image_processor, encoder.image_seq_length)
        for cb in trainer.callback_handler.callbacks:  # the time budget's clock as it ends (checkpoints: earlier)
            if isinstance(cb, ExportableState):
                trainer.state.stateful_callbacks[type(cb).__name__] = cb.state()
        trainer.state.save_to_json(str(tmp / "trainer_state.json"))  # the whole log history: the learning curve
        if is_lora(trainer.model):
            trained_on(trainer.model).write(tmp)
        for path in tmp.iterdir():
            os.replace(path, out / path.name)
    finally:
        if main:
            shutil.rmtree(tmp, ignore_errors=True)


def trained_on(model) -> TrainedOn:
    return TrainedOn.from_dict(getattr(unwrap(model).config, CONFIG_KEY))
