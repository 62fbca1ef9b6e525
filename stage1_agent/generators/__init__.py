"""Video generator backends (one file each) and the frame-count / resolution rules they share."""
