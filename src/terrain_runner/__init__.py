"""Terrain Runner: physics-based parkour skills from one motion clip each.

An implementation of Liu, Yin, van de Panne and Guo, "Terrain Runner: Control,
Parameterization, Composition, and Planning for Highly Dynamic Motions",
SIGGRAPH Asia 2012.
"""

__version__ = "0.1.0"
