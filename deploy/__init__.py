"""On-vehicle runtime: onnxruntime actors, path tracker, motor bridges, LiDAR driver. No torch, no scipy."""
