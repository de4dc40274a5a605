import argparse
from dataclasses import dataclass
from typing import Literal

import pytest

from lwmnav.config import ConfigError, add_config_arguments, config_from_args, field, from_dict, to_dict


@dataclass
class Inner:
    width: int = field(32, help="model width")
    dropout: float = field(0.1, help="dropout")


@dataclass
class Outer:
    name: str = field("x", help="run name")
    image_size: tuple[int, int] = field((64, 64), help="width, height")
    loss: Literal["mse", "infonce"] = field("mse", help="loss")
    frozen: bool = field(False, help="freeze encoder")
    model: Inner = field(default_factory=Inner, help="model")

    def __post_init__(self):
        if self.image_size[0] <= 0:
            raise ConfigError(f"`image_size` must be positive. Got {self.image_size}")


def parse(argv, tmp_path=None):
    p = argparse.ArgumentParser()
    add_config_arguments(p, Outer)
    return config_from_args(Outer, p.parse_args(argv))


def test_defaults_preset_and_flags_precedence(tmp_path):
    preset = tmp_path / "p.yaml"
    preset.write_text("name: preset\nmodel:\n  width: 64\n  dropout: 0.0\n")
    cfg = parse(["--config", str(preset), "--model.width", "128", "--image-size", "96,72", "--frozen", "true"])
    assert cfg.name == "preset"
    assert cfg.model.width == 128 and cfg.model.dropout == 0.0
    assert cfg.image_size == (96, 72)
    assert cfg.frozen is True
    assert parse([]).model.width == 32


def test_underscore_and_dash_flags_are_the_same():
    assert parse(["--image_size", "[10, 20]"]).image_size == (10, 20)


def test_bad_values_name_the_field(tmp_path):
    with pytest.raises(ConfigError, match=r"`model.width` must be an integer. Got 'wide'"):
        parse(["--model.width", "wide"])
    with pytest.raises(ConfigError, match=r"`loss` must be one of \['mse', 'infonce'\]"):
        parse(["--loss", "l1"])
    with pytest.raises(ConfigError, match=r"`image_size` must have 2 elements"):
        parse(["--image-size", "1,2,3"])
    with pytest.raises(ConfigError, match=r"`image_size` must be positive"):
        parse(["--image-size", "0,5"])
    with pytest.raises(ConfigError, match=r"unknown config field\(s\) model.depth"):
        from_dict(Outer, {"model": {"depth": 3}})
    bad = tmp_path / "bad.yaml"
    bad.write_text("- a list\n")
    with pytest.raises(ConfigError, match="must hold a mapping"):
        parse(["--config", str(bad)])
    with pytest.raises(ConfigError, match="does not exist"):
        parse(["--config", str(tmp_path / "missing.yaml")])


def test_to_dict_round_trips():
    cfg = parse(["--model.width", "7"])
    assert from_dict(Outer, to_dict(cfg)) == cfg


def test_a_preset_extends_another_and_overrides_its_fields(tmp_path):
    from lwmnav.config import load_yaml

    (tmp_path / "base.yaml").write_text("name: base\nmodel: {width: 16, dropout: 0.2}\n")
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "wide.yaml").write_text("extends: ../base.yaml\nmodel: {width: 48}\n")
    assert load_yaml(tmp_path / "sub" / "wide.yaml") == {"name": "base", "model": {"width": 48, "dropout": 0.2}}
    cfg = parse(["--config", str(tmp_path / "sub" / "wide.yaml"), "--model.dropout", "0.3"])
    assert (cfg.name, cfg.model.width, cfg.model.dropout) == ("base", 48, 0.3)
    # the simulator's wide preset is the demo's with another field of view
    assert load_yaml("configs/sim/wide.yaml") == {**load_yaml("configs/sim/default.yaml"), "fov_deg": 120.0}
    (tmp_path / "loop.yaml").write_text("extends: loop.yaml\n")
    with pytest.raises(ConfigError, match="loops back"):
        load_yaml(tmp_path / "loop.yaml")
    (tmp_path / "lost.yaml").write_text("extends: nowhere.yaml\n")
    with pytest.raises(ConfigError, match="does not exist .the `extends` of"):
        load_yaml(tmp_path / "lost.yaml")


def test_help_gives_the_default_a_run_gets_where_a_section_sets_its_own():
    """`train grpo`'s train section is TrainConfig(lr=1e-5, ...): --help says 1e-05, not TrainConfig's own default."""
    import argparse

    from lwmnav.config import add_config_arguments, effective_default
    from lwmnav.train.grpo import GRPORun
    from lwmnav.train.trainer import TrainConfig

    assert effective_default(GRPORun, "train.lr") == 1e-5 != TrainConfig().lr
    parser = argparse.ArgumentParser()
    add_config_arguments(parser, GRPORun)
    lr = next(a for a in parser._actions if "--train.lr" in a.option_strings)
    assert lr.help.endswith("(default: 1e-05)")


def test_a_section_given_in_part_keeps_the_defaults_its_own_section_sets():
    """`train grpo --train.out X` trains at the lr its help gives (1e-5), not TrainConfig's: a
    partial section is read over the section's default instance, not the class's field defaults."""
    from lwmnav.train.grpo import GRPORun
    from lwmnav.train.trainer import TrainConfig

    run = from_dict(GRPORun, {"policy": "p", "reward_model": "w", "data": {"dataset": "d"}, "train": {"out": "o", "seed": 3}})
    assert (run.train.lr, run.train.epochs, run.train.batch_size, run.train.seed) == (1e-5, 1, 8, 3) != (TrainConfig().lr,)
    assert from_dict(GRPORun, {"policy": "p", "reward_model": "w", "data": {"dataset": "d"}, "train": {"out": "o", "lr": 2e-4}}).train.lr == 2e-4
    # a section whose default is the class's own gets the same either way
    assert parse(["--model.width", "8"]).model == Inner(width=8)
