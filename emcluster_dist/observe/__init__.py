"""The observation layer: the only place that writes files (TensorBoard, Parquet, checkpoints, summary)."""
