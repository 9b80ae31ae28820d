"""From a trained model to the firmware: quantization, the bit-exact integer reference, the C
exporter and the inference backends."""
