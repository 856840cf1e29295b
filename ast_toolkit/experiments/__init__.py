"""Experiments over many campaigns: ``compare`` (every attacker over seeds at one budget), the
mutation and mechanism benchmarks, and throughput (simulator cost, worker and Ray scaling). Each
flies or resumes its campaigns through :mod:`ast_toolkit.campaign` and writes tables with the
command that recreates them."""
