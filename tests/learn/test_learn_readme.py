"""The README's learn commands, run top to bottom, leave the tree clean (issue 24 §6): no two training
commands share a run folder (the third used to be refused: "already holds a complete run"), every run a
later command reads is made by an earlier one, and nothing is written outside ``runs/``."""

from __future__ import annotations

import shlex
from pathlib import Path

from learn import train as T

ROOT = Path(__file__).resolve().parents[2]


def learn_commands() -> list[list[str]]:
    """The argument lists of the README's learn section's command block (comments dropped)."""
    text = (ROOT / "README.md").read_text()
    section = text[text.index("## Learning (`learn`)"):]
    block = section.split("```bash\n", 1)[1].split("```", 1)[0]
    return [shlex.split(line, comments=True) for line in block.splitlines() if line.strip()]


def test_the_readme_training_commands_use_one_run_folder_each():
    made, seen = [], 0
    for argv in learn_commands():
        if "learn.train" in argv:
            args = T.parser().parse_args(argv[argv.index("learn.train") + 1:])
            made.append(T.run_dir_of(args, T.make_config(args)))
            seen += 1
            if args.init_from is not None:
                assert Path(args.init_from).parent in made[:-1], args.init_from
        if "learn.evaluate" in argv:
            assert Path(argv[argv.index("--checkpoint") + 1]) in made, argv
        for flag in ("--out", "--results"):
            if flag in argv:
                assert argv[argv.index(flag) + 1].startswith("runs/"), argv  # the tree stays clean
    assert seen >= 5 and len(set(made)) == len(made), made
    assert all(str(p).startswith("runs/") for p in made)
