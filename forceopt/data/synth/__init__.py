"""The synthetic interaction benchmark that knows the true forces (``forceopt data synth``).

``generate(preset="demo", seed=0, out=Path) -> Path`` writes a DatasetForce dataset with ground truth;
see :mod:`forceopt.data.synth.generate` for the pipeline and :mod:`forceopt.data.synth.config` for the
presets.
"""

from forceopt.data.synth.config import PRESETS, SplitPlan, SynthConfig, make_config
from forceopt.data.synth.generate import generate, synthesize

__all__ = ["PRESETS", "SplitPlan", "SynthConfig", "generate", "make_config", "synthesize"]
