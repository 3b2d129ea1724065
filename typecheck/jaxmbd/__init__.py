"""The installed layout of jaxmbd for the type checker (``[tool.pyright]`` in pyproject.toml).

setuptools installs ``fitting/`` and ``datasets/`` as ``jaxmbd.fitting`` and ``jaxmbd.datasets``
(``package-dir``); the editable install maps them with an import hook, which static checkers
cannot follow. The two links here give pyright that layout on disk. This file only makes the
folder a regular package, so that pyright prefers it for those two subpackages; every other name
of ``jaxmbd`` resolves to the source in ``jaxmbd/``.
"""
