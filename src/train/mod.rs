//! Training, evaluation and metrics.
