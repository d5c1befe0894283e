"""tibrick: rigid-body-spring and PDS-FEM wave simulation of brick walls and sphere packings.

Importing tibrick never initialises Taichi; :mod:`tibrick.runtime` does, once.
"""
__version__ = "0.1.0"
