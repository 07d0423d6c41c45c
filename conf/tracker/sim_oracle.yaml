# Exact tracks from simulator state recorded with the demonstrations (`vista-demos demos.oracle=true`).
name: sim_oracle                # backend name (also names the track store folder)
occlusion_tol: 0.01             # m: a point is hidden when a surface is nearer than its depth minus this
occlusion_rel: 0.01             # extra tolerance as a fraction of the point's depth
