"""The stages of one fit (:func:`forceopt.fit.pipeline.fit_sequence`), in order, over one
:class:`~forceopt.fit.stages.state.FitState`:

1. :mod:`~forceopt.fit.stages.start`: the initial state (noise, outliers per frame, initialisation);
2–3. :mod:`~forceopt.fit.stages.solve`: warm start and full solve;
4. :mod:`~forceopt.fit.stages.refine`: refinement rounds and the clean-data continuation;
5. :mod:`~forceopt.fit.stages.cones`: the cone stage;
6. :mod:`~forceopt.fit.stages.assemble`: the :class:`~forceopt.fit.result.FitResult`;
7. :mod:`~forceopt.fit.stages.rescue`: a refit without the clicks the keypoint tracks reject.
"""
