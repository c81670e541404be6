"""Assemble the learn section of results/README.md from results/learn/*.md (run after a sweep):
``python results/learn/README_section.py`` replaces everything from the "## Learning" heading on."""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
readme = ROOT / "results" / "README.md"
head = (ROOT / "results" / "learn" / "README_head.md").read_text()
order = ("tab3", "fig8", "tab1", "tab2", "tab4", "fig7", "grads", "heads", "features", "reverse")
parts = [head]
for name in order:
    md = ROOT / "results" / "learn" / f"{name}.md"
    if md.is_file():
        parts.append(md.read_text().replace("### ", "#### ", 1) + f"\n![{name}](learn/{name}.png)\n")
    else:
        parts.append(f"#### {name}: not run in the standard sweep yet (`python -m learn.experiments --preset "
                     f"standard --only {name}`)\n")
text = readme.read_text()
cut = text.find("## Learning (`learn`)")
readme.write_text((text[:cut] if cut >= 0 else text.rstrip() + "\n\n") + "\n".join(parts))
