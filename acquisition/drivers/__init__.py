"""Hardware drivers (optional): GenICam cameras through `harvesters`, the Ouster LiDAR through `ouster-sdk`.

Neither package is needed to import this package; each driver imports its library when a device is opened and,
when it is missing, raises ImportError naming the pip extra that installs it.
"""

HARDWARE_EXTRA = "rgbnir-jax[hardware]"


def missing_library(package: str, what: str) -> ImportError:
    """The ImportError raised when an optional hardware library is absent."""
    return ImportError(f"{what} need the optional package '{package}', which is not installed; "
                       f"install it with: pip install '{HARDWARE_EXTRA}'")
