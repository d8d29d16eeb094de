"""The robots' MJCF models (one folder each), installed as the package data of
``qdsega.models``: this file makes the folder importable under that name, so that
``qdsega.sim.models`` finds the files with ``importlib.resources`` in an editable install
(which maps the name to this folder) and in a wheel (which carries a copy)."""
