"""Gait-analysis pipeline: from motion-capture trials to joint angles, torques and reports.

The layout follows the data flow (DESIGN §1):

- ``pipeline.io``: readers and writers of the file formats (C3D, TRC, MOT, VSK, OpenSim).
- ``pipeline.model``: the data the stages pass on: the trial, its axes, joint centres, geometry,
  anthropometric tables and the 3-D model's segment parameters, marker sets, subject values,
  contact masks, the 3-D segment frames, the normative reference curves, the typed stage results.
- ``pipeline.stages``: the stages in data-flow order (ingest with plates, events and gaps;
  calibration and joints; the 3-D model (``model_3d``: segment frames, static foot offsets,
  Cardan angles); planar; signals; dynamics with the planar and 3-D Newton–Euler, the GRF
  estimate and the norms; muscles; the analysis with cycles, spatiotemporal parameters and the
  task; the session's gait profile score), each a module of functions over the model.
- ``pipeline.report``: the writers of the outputs; they format, they compute nothing.
- ``pipeline.batch``: what runs trials: one trial through its stages (``run``), a batch over
  worker processes or a Dask cluster, the stage cache, session discovery.
- ``pipeline.simulation``: walks with known truth, for the tests.
- At the top: ``config`` (the typed settings), ``errors``, the public ``api`` and the ``cli``.

Imports go one way, io and model below the stages, the stages below report and batch, the API
and the CLI on top (tests/test_architecture.py finds no cycle).

What a user may call is named in ``__all__`` (DESIGN §5): :func:`process` for one trial file,
:func:`process_session` for a session folder, their result types, and the two errors they
raise (:mod:`pipeline.api`, :mod:`pipeline.errors`). Each is imported on first use, so that
``import pipeline`` stays cheap (every batch worker imports the package).
"""

__version__ = "0.1.0"

#: Public name → the module of the package that defines it.
_PUBLIC = {
    "process": "api",
    "process_session": "api",
    "ProcessedTrial": "api",
    "ProcessedSession": "api",
    "ConfigError": "errors",
    "TrialError": "errors",
}

__all__ = ["__version__", *_PUBLIC]


def __getattr__(name: str) -> object:
    """The public names of :data:`_PUBLIC`, imported on first use (PEP 562)."""
    if name not in _PUBLIC:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    from importlib import import_module

    value = getattr(import_module(f"{__name__}.{_PUBLIC[name]}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
