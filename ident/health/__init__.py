"""In-flight leg health from base and payload IMU data: hypothesis bank, frequency tracks."""
