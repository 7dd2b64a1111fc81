"""ccm: a batch deformer and checker for 2D character rigs.

Linear blend skinning, pose space deformation and the control cluster method of
Bukatov, Gridchina and Zastavnoy (2013), evaluated for every frame of a keyframed
animation and written as SVG/PNG frames, vertex CSVs and quality metrics.
"""

__version__ = "0.1.0"
