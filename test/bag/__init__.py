"""Tests of ckcm_ros.bag: the MCAP recorder, player and reader."""
