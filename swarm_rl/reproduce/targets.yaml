# The targets the reproduce run's controller section checks, each reported as met or missed
# with its measured figure (swarm_rl/reproduce/controller.py reads this file).
hold_min: 95        # % of the converged swarms that stay met for the hold window
starts_min: 95      # CR % from every start family, at every K of the section
starts_ratio: 1.3   # ... within this multiple of the expert's mean t_RV
p95_ratio: 1.5      # the 95th percentile of t_RV at the largest K, over the expert's mean
size_min:           # CR % at large K
  200: 95
  500: 90
assignment:         # particle assignment
  small_k: 20       # K up to this: small_min % within small_ratio x the expert's mean t_PA
  small_min: 95
  small_ratio: 1.3
  large_k: 50       # K above small_k up to this: large_min % within large_ratio x (larger K: reported)
  large_min: 90
  large_ratio: 1.5
