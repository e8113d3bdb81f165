"""What a robot needs to run an exported SDF: numpy and ONNX Runtime, nothing of the suite."""
