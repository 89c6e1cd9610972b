"""What a candidate is judged by, beside OPE: ground-truth rollouts in the simulator (``ground_truth``),
ranking and selection (``selection``) and state utilization (``utilization``)."""
