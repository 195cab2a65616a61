"""LiteVLP fine-tuning (InternVL backbone + multi-observation compression) on vimagen's converted datasets.

Modules: `data` (conversation Parquet sets -> chat text, image tokens, answer-only labels; the collator), `moc`
(multi-observation compression), `model` (the native InternVL model with MOC), `arguments` (the typed options of
`litevlp-train train`, parsed once), `train` (the Trainer run), `callbacks` (what a run measures and logs),
`outputs` (what a run may write into its --out), `policy` (`litevlp:CHECKPOINT` for `vimagen eval`), `stats` (MOC's
token counts on a set), `tiny` (a random checkpoint) with `presets` (its sizes), `tokenizer` and `processor` (the
image processor and processor config every checkpoint carries), `convert_internvl2` (original InternVL2
checkpoints to the native layout), `trained_on` (the format a checkpoint was trained on), `lora` (peft adapters,
merge), `export` (a plain InternVL checkpoint for servers), `grounding` (the image-token grounding loss's targets),
`constants` (the values these share), `configs/` (DeepSpeed ZeRO-2, FSDP), `cli` (`litevlp-train`). Needs the `train` extra: install the CPU or CUDA build of torch first (`pip install
torch==2.13.0`), then `pip install -e '.[train]'`.
"""
