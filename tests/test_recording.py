"""Generated datasets: shards load through Hugging Face datasets with their types; the CLI refuses bad input."""
import json

import numpy as np
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from vimagen.cli import app
from vimagen.dataset import image, iter_episodes, load_episode
from vimagen.recorder import EPISODE_FEATURES, ShardWriter

runner = CliRunner()


def test_dataset_round_trips_through_datasets(small_dataset):
    import datasets

    files = sorted(str(p) for p in small_dataset.glob("*.parquet"))
    ds = datasets.load_dataset("parquet", data_files=files, split="train")
    assert len(ds) == 8
    assert ds.features == EPISODE_FEATURES
    ep = ds[0]
    obs = ep["observations"][0]
    assert obs["rgb_front"].size == (256, 128) and obs["rgb_front"].mode == "RGB"
    assert np.asarray(obs["segm_top"]).shape == (128, 256)
    assert len(ep["observations"]) == len(ep["actions"]) + 1
    assert ep["success"] is True
    assert set(ds["task"]) == {"visual_manipulation", "rotate", "follow_order", "sweep_without_exceeding"}
    meta = json.loads((small_dataset / "meta.json").read_text())
    assert meta["episodes"] == 8 and sum(t["episodes"] for t in meta["tasks"].values()) == 8


def test_rows_hold_what_the_episode_was(small_dataset):
    for row in iter_episodes(small_dataset):
        seg = image(row["observations"][0]["segm_front"])
        ids = {o["obj_id"] for o in row["objects"]}
        assert ids & set(np.unique(seg).tolist()), "objects appear in the segmentation"
        for asset in row["prompt_assets"]:
            assert "{" + asset["name"] + "}" in row["prompt"]
            if asset["type"] == "object":
                seg_a = image(asset["segm_front"])
                assert (seg_a == asset["objects"][0]["obj_id"]).any()
                rgb = image(asset["rgb_front"])
                assert (rgb[seg_a == 255] == 255).all(), "object assets are on white"
        for a in row["actions"]:
            assert 0.2 < a["pose0_position"][0] < 0.8 and -0.55 < a["pose0_position"][1] < 0.55


def test_shard_is_complete_or_absent(tmp_path, world):
    from vimagen.sim.episode import run_episode

    ep = run_episode(world, "visual_manipulation", "train", 0)
    path = tmp_path / "x.parquet"
    with pytest.raises(RuntimeError):
        with ShardWriter(path, {}) as w:
            w.write(ep)
            raise RuntimeError("interrupted")
    assert list(tmp_path.iterdir()) == []
    with ShardWriter(path, {}) as w:
        w.write(ep)
    assert [p.name for p in tmp_path.iterdir()] == ["x.parquet"]
    assert pq.ParquetFile(path).metadata.num_rows == 1


def test_a_stop_while_the_shard_is_opened_leaves_no_temporary(tmp_path, monkeypatch):
    """SIGTERM raises inside the shard writer's __enter__ once its file exists (stop 23's CI failure left the empty,
    closed temporary): `with` then calls no __exit__, so __enter__ itself must remove it."""
    import gc

    import vimagen.recorder as recorder
    from vimagen.cliutil import Stopped

    real = recorder.pq.ParquetWriter

    def opened_then_stopped(*args, **kwargs):
        real(*args, **kwargs)  # the file is created; the writer is dropped unclosed, as a signal would leave it
        raise Stopped()

    monkeypatch.setattr(recorder.pq, "ParquetWriter", opened_then_stopped)
    with pytest.raises(Stopped):
        with ShardWriter(tmp_path / "x.parquet", {}):
            pass
    gc.collect()  # the abandoned writer closes itself (and writes its footer) when collected
    assert list(tmp_path.iterdir()) == []


def test_show_writes_contact_sheet(small_dataset, tmp_path):
    out = tmp_path / "sheet.png"
    result = runner.invoke(app, ["show", str(small_dataset), "--episode", "3", "--out", str(out)])
    assert result.exit_code == 0, result.output
    import cv2

    sheet = cv2.imread(str(out))
    row = load_episode(small_dataset, 3)
    assert sheet.shape[1] >= 1024 and sheet.shape[0] > 128 * len(row["observations"])


@pytest.mark.parametrize("args, message", [
    (["generate", "--tasks", "no_such_task", "--n", "1"], "unknown task"),
    (["generate", "--tasks", "rotate", "--n", "0"], "--n must be at least 1"),
    (["generate", "--tasks", "rotate", "--partition", "L9"], "unknown partition"),
    (["show", "/nonexistent/dataset"], "does not exist"),
])
def test_bad_cli_input_is_one_line_error(args, message, tmp_path):
    if args[0] == "generate":
        args = args + ["--out", str(tmp_path / "out")]
    result = runner.invoke(app, args)
    assert result.exit_code == 2
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1 and message in lines[0], result.output
    assert not (tmp_path / "out").exists()


def test_existing_output_is_refused(small_dataset):
    before = sorted(p.name for p in small_dataset.iterdir())
    result = runner.invoke(app, ["generate", "--tasks", "rotate", "--n", "1", "--out", str(small_dataset)])
    assert result.exit_code == 2 and "already exists" in result.output
    assert sorted(p.name for p in small_dataset.iterdir()) == before
