"""Assemble results/learn/standard.md, the `standard` sweep's report, from results/learn/*.md (run after a
sweep): ``python bench/learn_standard_report.py``. The prose is results/learn/standard_head.md; each
experiment's table and figure follow it in the paper's order. results/README.md links the report and
quotes its claims table."""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LEARN = ROOT / "results" / "learn"
ORDER = ("tab3", "fig8", "tab1", "tab2", "tab4", "fig7", "grads", "heads", "features", "reverse")


def report() -> str:
    parts = [(LEARN / "standard_head.md").read_text()]
    for name in ORDER:
        md = LEARN / f"{name}.md"
        if md.is_file():
            parts.append(md.read_text() + f"\n![{name}]({name}.png)\n")
        else:
            parts.append(f"### {name}: not run in the standard sweep yet (`python -m learn.experiments --preset "
                         f"standard --only {name}`)\n")
    return "\n".join(parts)


if __name__ == "__main__":
    (LEARN / "standard.md").write_text(report())
