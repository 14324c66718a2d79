"""Evolution: OpenAI-ES over one flat genome, the conditions, evaluation, budget, checkpoints."""
