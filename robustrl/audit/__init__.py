"""The audit: its stages (baseline, attacks, defense, showcase, results), the content-keyed job
helper they all use, run directories, executors (local processes, Ray) and progress.

Entry points are in :mod:`robustrl.audit.run`; this package imports nothing itself, so that
reading a submodule (say :mod:`robustrl.audit.rundir`) stays cheap.
"""
