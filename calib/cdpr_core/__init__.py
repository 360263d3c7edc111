"""cdpr_core: the bottom layer every cdpr package builds on.

Geometry (SO(3)/SE(3) helpers, pose errors, covariance transport), shared array types, atomic
file writes, YAML reading with errors that name the file and field, progress reporting and the
execution layer for parallel jobs. It imports no other ``cdpr_*`` package.
"""
