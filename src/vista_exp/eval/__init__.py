"""Rollout evaluation with receding horizon control, success statistics."""
