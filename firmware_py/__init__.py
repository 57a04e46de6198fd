"""FLN adaptive power system stabilizer: the controller that runs on the exciter board.

The algorithm is that of S. Srinivasan, "A Functional Link Network Based Adaptive Power
System Stabilizer", M.Sc. thesis, University of Saskatchewan, 2011: a Functional Link Network
identifier trained by recursive least squares with a variable forgetting factor (Chapter 2),
linearised to a third-order ARMA model, feeding a self-optimising pole-shift controller
(Chapters 3 and 4). :class:`firmware_py.controller.Controller` is the one pure
implementation that the offline studies, the HIL rig and the real-time service all run.
"""

__version__ = "0.1.0"


def package_version() -> str:
    """The installed distribution's version (``fln-apss``), else :data:`__version__`."""
    from importlib import metadata

    try:
        return metadata.version("fln-apss")
    except metadata.PackageNotFoundError:
        return __version__
