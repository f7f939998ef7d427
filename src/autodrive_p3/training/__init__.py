"""Trainers built from params: TRL configs filled from params sections verbatim."""
