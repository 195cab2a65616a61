"""What serving drops from a MOC-trained model: a tiny model overfit with MOC on 8 litevlp-m samples, then its answers
on those samples with MOC as trained (`litevlp:`) against MOC dropped (`transformers:` on the `--drop-moc` export,
which is what vLLM runs). Teacher-forced answer loss and token / coordinate-digit accuracy, and greedy answers equal
to the training answer. A fresh WORK each time (about 3 minutes on 2 CPU cores):

    python benchmarks/moc_drop.py --work moc-drop-work

It measures how far the served function is from the trained one, not closed-loop success (an overfit tiny model
succeeds at nothing in closed loop either way).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

TASKS = "visual_manipulation,rotate,follow_order,sweep_without_exceeding"


def run(*cmd: str) -> None:
    print("$", " ".join(cmd), flush=True)
    subprocess.run(cmd, check=True)


def figures(checkpoint: Path, export: Path, data: Path, samples: int = 8) -> list[str]:
    import numpy as np
    import torch

    from litevlp_train import moc
    from litevlp_train.callbacks import HeldOutMetrics
    from litevlp_train.data import ChatEncoder, ConversationDataset, decode_images, load_sets, row_turns
    from litevlp_train.model import load_model
    from litevlp_train.policy import LiteVLPPolicy
    from litevlp_train.served import TransformersPolicy
    from litevlp_train.train import make_collator

    torch.set_num_threads(1)
    rows = load_sets([data]).select(range(samples))
    model, encoder = load_model(checkpoint).eval(), ChatEncoder.from_pretrained(checkpoint)
    encoded = [ConversationDataset(rows, encoder)[i] for i in range(samples)]
    lines = []
    for name, config in (("MOC as trained (litevlp:)", moc.MOCConfig()), ("MOC dropped", moc.MOCConfig(False))):
        f = HeldOutMetrics(encoded, make_collator(model, encoder, config), encoder)(model)
        lines.append(f"{name}: answer loss {f.loss:.3f}, token accuracy {f.accuracy:.3f}, "
                     f"coordinate-digit accuracy {f.coord_accuracy:.3f}")
    ours = LiteVLPPolicy(checkpoint, max_new_tokens=200, device="cpu")
    served = TransformersPolicy(export, max_new_tokens=200, device="cpu")
    right = [0, 0]
    for i in range(samples):
        human, answer = row_turns(rows[i])
        images = [np.asarray(im) for im in decode_images(rows[i]["images"])]
        right[0] += ours.answer(human, images, rows[i]["image_roles"]) == answer.strip()
        right[1] += served.answer(human, images) == answer.strip()
    lines.append(f"greedy answers equal to the training answer: litevlp: {right[0]}/{samples}, "
                 f"transformers: on the --drop-moc export {right[1]}/{samples}")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", type=Path, required=True, help="A new directory for the data and the runs.")
    parser.add_argument("--steps", type=int, default=160)
    args = parser.parse_args()
    w = args.work
    if w.exists():
        sys.exit(f"error: --work {w} exists; give a new directory")
    run("vimagen", "generate", "--tasks", TASKS, "--n", "8", "--out", str(w / "vima"))
    run("vimagen", "convert", str(w / "vima"), "--format", "litevlp-m", "--out", str(w / "m"))
    run("litevlp-train", "make-tiny", str(w / "tiny"), "--data", str(w / "m"), "--image-size", "112")
    run("litevlp-train", "train", "--data", str(w / "m"), "--model", str(w / "tiny"), "--out", str(w / "moc"),
        "--max_samples", "8", "--max_steps", str(args.steps), "--per_device_train_batch_size", "8",
        "--learning_rate", "5e-3", "--use_cpu", "True", "--save_steps", "1000", "--seed", "0", "--report_to", "none")
    run("litevlp-train", "export-serving", str(w / "moc"), str(w / "served"), "--drop-moc")
    run("litevlp-train", "moc-stats", "--data", str(w / "m"), "--model", str(w / "moc"))
    print("\n".join(figures(w / "moc", w / "served", w / "m")))


if __name__ == "__main__":
    main()
