"""The package version, at the bottom of every layer: the one source of pyproject's version
(``[tool.setuptools.dynamic]``) and of ``adaptarm --version``."""

__version__ = "0.3.0.dev0"
