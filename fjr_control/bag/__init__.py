"""rosbag2 writing and reading for the recorder and ``fjr analyze``."""
