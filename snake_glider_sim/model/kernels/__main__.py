"""``python -m snake_glider_sim.model.kernels``: compile every kernel into Numba's on-disk cache
(``make setup`` runs it)."""
from snake_glider_sim.model.kernels import warm_up

warm_up()
print("snake_glider_sim.model.kernels: kernels compiled and cached")
