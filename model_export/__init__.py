"""slipsense model_export: dataset, training, quantization, integer reference and C exporter."""
