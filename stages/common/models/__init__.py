"""Robot hands, task objects and the task-hand scenes built from them."""
