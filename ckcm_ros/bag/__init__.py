"""Recording, replay and reading of rosbag2 MCAP bags (ckcm_recorder, ckcm_player)."""
