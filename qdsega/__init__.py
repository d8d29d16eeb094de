"""QDSEGA: Q-learning with Dynamic Structuring of Exploration Space based on GA.

The robot-agnostic core (``config``, ``ga``, ``subset``, ``qlearning``, ``fitness``,
``layered``, ``upper_agent``, ``runner``) and the robots as tasks (``qdsega.tasks``).
"""

__version__ = "0.1.0"
