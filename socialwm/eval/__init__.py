"""Closed-loop evaluation: the fixed test episodes, goals and subgoals, one episode runner for every method."""
