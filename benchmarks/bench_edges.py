"""Cost of the feet-edge mask lookup per control step: the exact box-based masks (numba on the host, and the
torch path used on other devices) against the old 2 cm grid lookup, in the same run.

    python benchmarks/bench_edges.py
"""
import time, numpy as np, torch
from sparsewalk.config import TerrainConfig, SimConfig, TERRAIN_TYPES
from sparsewalk.terrain.world import TerrainPool
from sparsewalk.terrain.edges import codes_from_distance
from sparsewalk.sensors.heightmap import HeightSampler
torch.set_num_threads(2)
cfg=TerrainConfig()
pool=TerrainPool(tuple(t for t in TERRAIN_TYPES), cfg, SimConfig(), variants=4, seed=0)
N=1024
g=torch.Generator().manual_seed(0)
tile=torch.randint(0,len(pool),(N,),generator=g)
xy=torch.stack([torch.rand(N,4,generator=g)*9+0.2, (torch.rand(N,4,generator=g)-0.5)*2.8],-1)
# old path: a (P,H,W) uint8 grid lookup
masks=torch.zeros(pool.heights.shape,dtype=torch.uint8)
sampler=HeightSampler(pool.heights,pool.floor,cfg.resolution,cfg.tile_width)
pen=pool.edges.penalty
def old():
    idx,ok=sampler.cells(tile,xy); code=masks.view(-1)[idx].long(); return torch.where(ok,pen[code],torch.zeros(()))
def new(): return pool.edges.penalty_at(tile,xy)
def newt(): return pool.edges.penalty[pool.edges.codes_torch(tile,xy)]
for f in (old,new,newt): f()
for rep in range(3):
    res={}
    for name,f in (("old grid",old),("exact numba",new),("exact torch",newt)):
        ts=[]
        for _ in range(200):
            t0=time.perf_counter(); f(); ts.append(time.perf_counter()-t0)
        res[name]=np.median(ts)*1e3
    print(" ".join(f"{k}={v:.3f}ms" for k,v in res.items()), f"ratio new/old={res['exact numba']/res['old grid']:.2f}")
# agreement of numba and torch on random points
a=pool.edges.codes(tile,xy); b=pool.edges.codes_torch(tile,xy); print("numba==torch", bool((a==b).all()))
