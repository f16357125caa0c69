import sys
# cyclictest --histfile: lines "NNNNNN CCCCCC" (µs, count), comments with '#', overflows line.
counts={}; over=0
for line in open(sys.argv[1]):
    if line.startswith('# Histogram Overflows'):
        over=int(line.split(':')[1].split()[0])
    if line.startswith('#') or not line.strip(): continue
    f=line.split()
    counts[int(f[0])]=counts.get(int(f[0]),0)+int(f[1])
n=sum(counts.values())+over
def q(p):
    r=max(1,int(-(-p*n//1))); acc=0
    for us in sorted(counts):
        acc+=counts[us]
        if acc>=r: return us
    return '>hist'
late=sum(c for us,c in counts.items() if us>900)+over
mx=max((u for u,c in counts.items() if c), default=0)
print(f"n {n} p50 {q(.5)} p90 {q(.9)} p99 {q(.99)} p99.9 {q(.999)} max {'>20000' if over else mx} µs; >0.9 ms late {late} ({100*late/n:.2f} %)")
