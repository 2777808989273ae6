"""Suction pick-and-place primitive, the /mira/kit action and kit_once."""
