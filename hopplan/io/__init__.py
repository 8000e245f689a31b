"""Files in and out: the recording format, atomic outputs, hop files, URDF export, testbed importers."""
