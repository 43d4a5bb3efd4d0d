"""Tests of ckcm_ros.tools: demo, analyzer, paper reproduction, process management."""
