import sys, time, resource, yaml
from groundstation.mission import mission_from_dict
from groundstation.planner import FleetPlanner
doc=yaml.safe_load(open('groundstation/missions/reach-avoid-2.yaml'))
doc['horizon']=float(sys.argv[1])
if len(sys.argv)>2: doc['drones']=[{"id": f"d{j}", "start": [0.0+0.1*j, 0.0, 1.75]} for j in range(int(sys.argv[2]))]
m=mission_from_dict(doc,'x')
t=time.perf_counter(); P=FleetPlanner(m, max_starts=1); tb=time.perf_counter()-t
r1=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss/1024
print(sys.argv[1:], 'K',P.K,'S',P.S,'build %.1fs'%tb, 'rss after build %.0f MB'%r1, flush=True)
