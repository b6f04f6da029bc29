"""The paper's ten feature families (section III.B), one module per family.

Contract shared by every family module
--------------------------------------
* Input: ``frame``, a 2-D grayscale ``float32`` array whose height and width are multiples of
  ``cell_size`` (the caller crops with :func:`monoobs.grid.crop_to_grid`), values 0..255.
  Flow also takes the previous frame (``None`` for the first frame of a source).
* Output: ``(n_cells, k)`` ``float64`` array, cells in row-major order (``grid.cell_view``),
  finite for every input (flat, saturated and first frames included), deterministic.
* A ``*_names(...)`` function gives the ``k`` column names (``hog_017``...), same parameters.
* Whole-frame operations (filters, flow) run once per frame and are pooled per cell;
  per-cell descriptors work on the ``(n_cells, cell_size, cell_size)`` stack at once.
  No Python loop over cells on the hot path.
* Families that need a learned basis (the PCA ones) return the raw per-cell descriptor here;
  :class:`monoobs.extract.FeatureExtractor` fits and applies the basis.
"""

FAMILIES = (
    "hog",        # 1  gradient.hog_features
    "e1",         # 2  gradient.e1_descriptors -> PCA
    "ehog",       # 3  gradient.ehog_descriptors -> PCA
    "hessian",    # 4  hessian.hessian_features
    "moments",    # 5  moments.moment_features
    "texture",    # 6  texture.texture_features
    "flow",       # 7  flow.flow_divergence_features
    "entropy",    # 8  histogram.entropy_features
    "hist_pca",   # 9  histogram.cell_histograms -> PCA
    "bss",        # 10 histogram.bss_features
)
