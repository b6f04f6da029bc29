"""monoobs: wall vs object detection in indoor monocular video (after Kumar & Mansur).

The library is pure Python over numpy, OpenCV and scikit-learn; it never imports the web stack.
"""

__version__ = "0.1.0"
