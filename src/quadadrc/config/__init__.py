"""Configuration specifications: one schema per concept, composed into the three files.

- :mod:`~quadadrc.config.base` — strict models, the one TOML reader, ``--set``,
  ``extends``, renamed fields, one-line problems;
- :mod:`~quadadrc.config.outer` — :class:`OuterLoopSpec` (the outer ADRC loop) and its one
  conversion to ``qa_outer_params``, with the design's acceptance checks;
- :mod:`~quadadrc.config.sticks` — the stick map and thrust map;
- :mod:`~quadadrc.config.reference` — reference segments and LAB.toml's flight plan;
- :mod:`~quadadrc.config.plant` — the paper model and the rigid body;
- :mod:`~quadadrc.config.scenario` (paper model), :mod:`~quadadrc.config.flight` (flight
  scenario), :mod:`~quadadrc.config.lab` (LAB.toml), composed from them.
"""
