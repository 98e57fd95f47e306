"""Code shared by every stage: artifact IO, schemas, geometry, errors, progress.

Imports no stage. Stages import from here; they never import each other's internals.
"""
