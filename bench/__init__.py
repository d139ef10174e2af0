"""Benchmarks and research tools: run by ``scripts/bench.sh``, not installed."""
