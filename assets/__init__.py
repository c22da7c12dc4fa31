"""The spacecraft mesh the viewer shows (``spacecraft.glb``) and the script that builds it.

Installed as ``viewer.assets`` (see ``[tool.setuptools.package-dir]`` in ``pyproject.toml``), so
``importlib.resources.files("attitude_lab.viewer.assets")`` finds the mesh in a wheel as in a
checkout.
"""
