"""What a researcher changes: the observation, the formation schedules and the scenarios."""
