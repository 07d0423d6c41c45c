# Negative mean cosine similarity between student and teacher action latents (the paper's default).
name: cosine                    # distillation loss
