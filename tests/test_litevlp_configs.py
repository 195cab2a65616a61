"""The shipped DeepSpeed ZeRO-2 / ZeRO-3 and FSDP configs: they parse, the Trainer's arguments take them, and every value
they leave to the Trainer ("auto") is filled. Sharding itself needs GPUs (and deepspeed); not run here."""

import json
from pathlib import Path

import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("transformers")

CONFIGS = Path(__file__).resolve().parent.parent / "litevlp_train" / "configs"


@pytest.fixture(scope="module")
def tiny_model():
    from litevlp_train.model import LiteVLPForConditionalGeneration
    from litevlp_train.presets import tiny_config
    from litevlp_train.tokenizer import build_tokenizer, template_corpus

    return LiteVLPForConditionalGeneration(tiny_config(build_tokenizer(template_corpus())))


def training_args(tmp_path, *extra):
    from litevlp_train.arguments import parse

    return parse(["--model", "M", "--data", "D", "--output_dir", str(tmp_path), "--use_cpu", "True",
                  "--learning_rate", "3e-5", "--per_device_train_batch_size", "2", "--gradient_accumulation_steps",
                  "4", *extra])[2]


def filled_deepspeed(name: str, model, tmp_path):
    """The shipped DeepSpeed config `name` as the Trainer fills its "auto" values for `training_args`: transformers'
    filling over accelerate's parsing, without the deepspeed package's version check (deepspeed does not install on
    every CPU machine)."""
    from accelerate.utils.deepspeed import HfDeepSpeedConfig as Parsed
    from transformers.integrations.deepspeed import HfTrainerDeepSpeedConfig

    class Filled(HfTrainerDeepSpeedConfig, Parsed):
        pass

    config = Filled.__new__(Filled)
    Parsed.__init__(config, str(CONFIGS / name))
    config._dtype, config.mismatches = None, []
    args = training_args(tmp_path)
    config.trainer_config_process(args)
    config.trainer_config_finalize(args, model, num_training_steps=100)
    assert "auto" not in json.dumps(config.config), config.config
    return config


def test_zero2_config_is_complete_once_the_trainer_fills_its_auto_values(tiny_model, tmp_path):
    raw = json.loads((CONFIGS / "zero2.json").read_text())
    assert raw["zero_optimization"]["stage"] == 2 and "offload_optimizer" not in raw["zero_optimization"]
    config = filled_deepspeed("zero2.json", tiny_model, tmp_path)
    filled = config.config
    assert filled["train_micro_batch_size_per_gpu"] == 2 and filled["gradient_accumulation_steps"] == 4
    assert filled["optimizer"]["params"]["lr"] == 3e-5 and filled["optimizer"]["params"]["weight_decay"] == 0.01
    assert filled["optimizer"]["params"]["betas"] == [0.9, 0.999]  # LiteVLP's recipe, from the arguments
    hidden = tiny_model.config.text_config.hidden_size
    assert filled["zero_optimization"]["reduce_bucket_size"] == hidden * hidden
    assert config.is_zero2() and not config.is_offload()


def test_zero3_config_is_complete_and_saves_whole_weights(tiny_model, tmp_path):
    config = filled_deepspeed("zero3.json", tiny_model, tmp_path)
    filled = config.config
    assert config.is_zero3() and filled["zero_optimization"]["stage3_gather_16bit_weights_on_model_save"] is True
    hidden = tiny_model.config.text_config.hidden_size
    assert filled["zero_optimization"]["stage3_param_persistence_threshold"] == 10 * hidden
    assert filled["train_micro_batch_size_per_gpu"] == 2 and filled["optimizer"]["params"]["lr"] == 3e-5


def test_zero2_config_through_the_trainer_arguments_where_deepspeed_is_installed(tmp_path):
    pytest.importorskip("deepspeed")
    args = training_args(tmp_path, "--deepspeed", str(CONFIGS / "zero2.json"))
    assert args.hf_deepspeed_config.is_zero2()
    assert args.hf_deepspeed_config.config["train_micro_batch_size_per_gpu"] == 2


def test_fsdp_config_wraps_layers_the_model_has(tiny_model, tmp_path):
    args = training_args(tmp_path, "--fsdp", "--fsdp_config", str(CONFIGS / "fsdp.json"))
    plugin = args.fsdp_plugin_args
    assert plugin["fsdp_version"] == 2 and plugin["auto_wrap_policy"] == "TRANSFORMER_BASED_WRAP"
    assert plugin["state_dict_type"] == "FULL_STATE_DICT"  # checkpoints stay whole native directories
    wrapped = plugin["transformer_cls_names_to_wrap"].split(",")
    classes = {type(m).__name__ for m in tiny_model.modules()}
    assert wrapped and all(name in classes for name in wrapped), (wrapped, sorted(classes))
    # Every decoder layer and ViT layer is one unit: their count is what FSDP shards by.
    assert sum(type(m).__name__ in wrapped for m in tiny_model.modules()) == 4
