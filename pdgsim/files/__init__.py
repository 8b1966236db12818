"""The files pdgsim reads and writes (DESIGN.md "Scenario files", "Artifacts"): scenario TOML,
plan .npz, run MCAP (``log`` writes, ``runlog`` reads, killed logs included)."""
