"""The pipeline's stages: one module (or sub-package) per stage, each exporting ``STAGE``.

The run order and the lazy import strings live in ``hybridnav.pipeline.registry``;
the contract between a stage and the runner is ``hybridnav.stages.contract``.
"""
