"""Dispersion campaigns: seeded dispersions and the offline flight of one sample."""
