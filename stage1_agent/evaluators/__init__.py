"""Evaluator backends: score a clip on PA, PP, VQ (0..100) with a structured critique."""
