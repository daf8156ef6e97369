"""The pipeline: manifest model and safe IO, fingerprints, Prefect flows, runners and the CLI.

Importing this package is cheap: Prefect is imported only by ``pipeline.flows`` and
``pipeline.runners`` (used by ``arter run``), never by the manifest layer.
"""
