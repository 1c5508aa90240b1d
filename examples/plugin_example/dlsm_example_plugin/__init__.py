"""Example plugin package for dlsm-plugin: parts registered by entry point (see pyproject.toml).

* :class:`~dlsm_example_plugin.pulses.Gaussian`, a pulse (``[source] pulse = "gaussian"``);
* :class:`~dlsm_example_plugin.joints.Infilled`, a joint law (``[[joints]] law = "infilled"``).
"""
