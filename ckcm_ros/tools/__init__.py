"""Tools above the nodes: demo, analyzer, paper reproduction, process management."""
