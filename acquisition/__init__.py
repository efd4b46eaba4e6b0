"""Acquisition for the RGB-NIR stereo rig: drivers, a simulated rig, four-stream synchronisation, crash-safe
storage in the released dataset's layout, and calibration.  See acquisition/README.md.

Submodules are imported on demand (`acquisition.sync`, `acquisition.storage`, ...); importing this package
loads nothing heavy.
"""
