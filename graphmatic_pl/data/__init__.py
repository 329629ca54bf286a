"""Data: sampling (``generate``), collision checks (``collision``), duplicate filtering (``distinct``), Parquet
storage (``storage``), graph features of D-H rows and poses (``features``), datasets of graphs (``graphs``) and
the Lightning data module (``datamodule``)."""
