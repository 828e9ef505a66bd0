"""One real Azure Kinect time-of-flight depth frame (pyk4a test assets, MIT); see README.md."""
