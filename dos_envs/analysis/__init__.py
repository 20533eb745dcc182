"""Analyses over DOS episodes (occlusion statistics)."""
