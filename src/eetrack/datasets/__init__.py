"""Datasets: the sequence folder format and readers/writers of motion-capture files."""
