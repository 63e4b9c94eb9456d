"""drift-edge: the DRIFT paper's multispectral terrain classifiers on an edge CPU."""
__version__ = "0.1.0"
