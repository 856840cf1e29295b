"""Evaluation: where rollouts fly. One protocol (:mod:`~ast_toolkit.evaluation.base`: a task in, an
outcome out), and its backends: worker processes or this process (:mod:`~ast_toolkit.evaluation.local`)
and Ray actors (:mod:`~ast_toolkit.evaluation.ray`). Every backend gives the same outcomes, bit for
bit, in any order of completion."""
