"""What both robots' MuJoCo physics share: model loading, transitions simulated until their
verdict is known, their health check and the lower agents' verdicts, the transition cache,
rendering.

Each robot's physics module (``qdsega.tasks.<robot>.physics``) keeps only what is the
robot's own: its model edits, its lower agents' schedule, its verdicts and its reference.
"""
