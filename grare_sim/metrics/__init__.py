"""The figures: offline AP and its helpers, the closed-loop metrics, intervals, the paired-state statistics."""
