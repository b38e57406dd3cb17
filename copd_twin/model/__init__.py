"""The physiology: a pure numerical core (numpy/numba; no rclpy, no rerun).

One module per block of the paper's loop: ``process`` (``lungs``, ``circulation``,
``transport``), ``sensor``, ``controller``, ``actuator``; ``loop`` composes them in process,
``reference`` is the independent monolithic solver. Parameters: ``params`` (loaded from config/
YAML by ``config``), scenarios: ``scenario``, symbols and units: ``glossary``.
"""
