"""weedbot bring-up: the graph runner, bag record/play, and the main replay job."""
