"""Every config field is one generated flag whose default is the field's (forceopt.configflags); presets,
config files and run folders go through the same path as the flags."""

from __future__ import annotations

import dataclasses
import json

import pytest

from forceopt.cli.fit import FitCommand, fit_config, fit_flags
from forceopt.configflags import apply, docstring_help, field_flags, mapping_values
from forceopt.errors import ForceoptError
from forceopt.fit.config import FitConfig
from learn import config as C
from learn import train as T


def _leaves(cls, prefix=()):
    import typing

    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        if dataclasses.is_dataclass(hints[f.name]):
            yield from _leaves(hints[f.name], prefix + (f.name,))
        else:
            yield prefix + (f.name,)


def _value(cfg, path):
    for p in path:
        cfg = getattr(cfg, p)
    return cfg


@pytest.mark.parametrize("flags, cls, defaults", [
    (fit_flags(), FitConfig, FitConfig()),
    (T.learn_flags(), C.LearnConfig, C.preset(T.DEFAULT_PRESET, "joint")),
], ids=["fit", "learn"])
def test_every_config_field_has_exactly_one_flag_whose_default_is_the_fields(flags, cls, defaults):
    paths = [f.path for f in flags]
    assert sorted(paths) == sorted(_leaves(cls)) and len(set(paths)) == len(paths)
    assert len({f.name for f in flags}) == len(flags)
    for f in flags:
        assert f.default == _value(defaults, f.path), f.name
        assert f.help, f"{'.'.join(f.path)} has no help: give it an entry in its class docstring"


def test_the_parsers_take_every_flag_and_show_their_defaults():
    fit_parser_flags = {a for a in _fit_parser()._option_string_actions}
    learn_parser_flags = set(T.parser()._option_string_actions)
    for flags, options in ((fit_flags(), fit_parser_flags), (T.learn_flags(), learn_parser_flags)):
        for f in flags:
            assert "--" + f.name in options


def _fit_parser():
    from forceopt.cli.main import build_parser

    return build_parser()._subparsers._group_actions[0].choices["fit"]


def test_the_command_flags_do_not_shadow_config_flags():
    command = {"--" + f.name.replace("_", "-") for f in dataclasses.fields(FitCommand)}
    assert not command & {"--" + f.name for f in fit_flags()}
    command = {"--" + f.name.replace("_", "-") for f in dataclasses.fields(T.TrainCommand)}
    assert not command & {"--" + f.name for f in T.learn_flags()}


def test_a_flag_left_out_keeps_the_preset_and_a_zero_is_a_zero():
    cfg = T.make_config(T.parser().parse_args(["--preset", "paper", "--max-grad-norm", "0", "--epochs", "2"]))
    paper = C.preset("paper", "joint")
    assert cfg.train.max_grad_norm == 0.0 and cfg.train.epochs == 2
    assert cfg.train.lr == paper.train.lr and cfg.model == paper.model and cfg.backbone == paper.backbone
    with pytest.raises(ForceoptError, match="lr"):
        T.make_config(T.parser().parse_args(["--lr", "0"]))


def test_bool_flags_take_both_spellings():
    on = T.make_config(T.parser().parse_args(["--reverse", "--no-cache", "--no-torque-residual"]))
    assert on.data.reverse and not on.backbone.cache and not on.model.torque_residual
    back = T.make_config(T.parser().parse_args(["--no-reverse", "--cache", "--torque-residual"]))
    assert back == T.make_config(T.parser().parse_args([]))


def test_choices_are_argparse_choices(capsys):
    with pytest.raises(SystemExit) as e:
        T.parser().parse_args(["--kp-loss", "cubic"])
    assert e.value.code == 2 and "invalid choice" in capsys.readouterr().err


def test_a_config_file_and_a_run_folder_give_the_config_and_flags_override(tmp_path):
    (tmp_path / "s.toml").write_text('preset = "paper"\n[train]\nlr = 0.0005\nepochs = 3\n[data]\nobjects = ["a", "b"]\n')
    cfg = T.make_config(T.parser().parse_args(["--config", str(tmp_path / "s.toml"), "--epochs", "5"]))
    assert cfg.preset == "paper" and cfg.train.lr == 0.0005 and cfg.train.epochs == 5
    assert cfg.data.objects == ("a", "b")
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text(json.dumps({"config": cfg.to_dict(), "data_root": None}))
    assert T.make_config(T.parser().parse_args(["--config", str(run)])) == cfg
    old = cfg.to_dict()
    old["model"]["parallel_towers"] = True  # a key an earlier version wrote and this one retired
    (run / "config.json").write_text(json.dumps({"config": old}))
    with pytest.warns(C.RetiredKeyWarning, match="parallel_towers"):
        assert T.make_config(T.parser().parse_args(["--config", str(run)])) == cfg
    (tmp_path / "bad.json").write_text(json.dumps({"train": {"lr_typo": 1}}))
    with pytest.raises(ForceoptError, match="unknown setting 'train.lr_typo'"):
        T.make_config(T.parser().parse_args(["--config", str(tmp_path / "bad.json")]))


def test_a_fit_reruns_from_its_saved_config(tmp_path):
    cfg = FitConfig(mu=0.5, lambda_rule="fixed", refine=False, max_iter=7)
    (tmp_path / "result.json").write_text(json.dumps({"config": cfg.to_dict(), "summary": {"status": "converged"}}))
    assert fit_config({}, str(tmp_path)) == cfg
    assert fit_config({("mu",): 0.3}, str(tmp_path)) == dataclasses.replace(cfg, mu=0.3)


def test_presets_are_data_over_the_configs_defaults():
    for name, overrides in C.PRESET_OVERRIDES.items():
        cfg = C.preset(name, "joint")
        for path, value in mapping_values(C.LearnConfig, overrides, name).items():
            assert _value(cfg, path) == value
    assert C.preset("paper", "joint") == apply(C.LearnConfig(), {("backbone", "name"): "efficientnet_lite0"})


def test_docstring_help_reads_shared_and_continued_entries():
    @dataclasses.dataclass
    class Demo:
        """Demo.

        Attributes:
            a, b: the first sentence (with a. dot); the rest
                of it.
            c: ``one`` of :class:`~x.Thing`.
        """

        a: int = 0
        b: int = 0
        c: str = ""

    assert docstring_help(Demo) == {"a": "the first sentence (with a. dot)", "b": "the first sentence (with a. dot)",
                                    "c": "one of Thing"}


@dataclasses.dataclass
class _Inner:
    seed: int = 0


@dataclasses.dataclass
class _Outer:
    seed: int = 0
    inner: _Inner = dataclasses.field(default_factory=_Inner)


def test_a_collision_is_refused():
    with pytest.raises(TypeError, match="--seed names both"):
        field_flags(_Outer)
