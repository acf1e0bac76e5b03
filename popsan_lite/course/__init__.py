"""The course: the notebooks' exercise checkers, the shipped checkpoints, the course site, and
``paths``, the one place that says where the repository's course material lies."""
