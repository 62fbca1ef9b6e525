"""Prompt-VLM backends: write the enhanced ego-motion prompt from (instruction, first image)."""
