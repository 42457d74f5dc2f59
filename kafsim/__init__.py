"""kafsim: co-simulation and hardware-in-the-loop toolkit for the 4-DOF knee and ankle-foot
rehabilitation robot of Alipour, Mahjoob, Fakhari and Nazarian.

One import namespace. Its subpackages are the repository's top-level folders, mapped by
``pyproject.toml`` (``[tool.setuptools] package-dir``), in layers whose imports only point down
(docs/architecture.md; import-linter checks it in ``make test``), from the top:

- :mod:`kafsim.cli` (``kafsim/cli/``): the ``kafsim`` command line;
- :mod:`kafsim.sessions` (``kafsim/sessions/``): a session composed from its parts (controller
  backend, recorder), and many sessions at once (runner, suites);
- :mod:`kafsim.hw_bridge` (``hw_bridge/``): the serial protocol, the bridge and the firmware targets;
  :mod:`kafsim.design` (``design/``): the kinematic design of the S/P axis (paper sec. 3);
- :mod:`kafsim.orchestrator` (``orchestrator/``): the co-simulation master and recording;
- :mod:`kafsim.fmus` (``fmus/``): plant, controller (its C core) and board-IO models and their FMUs;
- the ground: :mod:`kafsim.errors`, :mod:`kafsim.native` (the C build and its cache),
  :mod:`kafsim.terminal` (output and progress), :mod:`kafsim.scenarios` (the presets, package data).
"""

from importlib.metadata import PackageNotFoundError, version as _version

try:
    __version__ = _version("kafsim")
except PackageNotFoundError:  # pragma: no cover - a source tree that was never installed
    __version__ = "0+unknown"

__all__ = ["__version__"]
