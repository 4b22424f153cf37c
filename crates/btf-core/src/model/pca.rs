//! PCA baseline (being written).
