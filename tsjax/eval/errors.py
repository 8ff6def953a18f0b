"""The evaluation's bad-input error."""


class EvaluationError(ValueError):
  """Bad evaluation input (one-line message; exit 2 in the command-line tools)."""
