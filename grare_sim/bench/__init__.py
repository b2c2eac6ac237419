"""The bench: the runner of both protocols, its worker processes, the Ray backend and the report."""
