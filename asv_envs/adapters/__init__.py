"""Adapters over the batched simulator: Gymnasium, PettingZoo, the SB3 vec env and policy files."""
