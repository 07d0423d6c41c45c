# Mean Euclidean (L2) distance between student and teacher action latents (the paper's "VISTA (L2)").
name: l2                        # distillation loss
