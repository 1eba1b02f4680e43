// Relax a cluster (tools/evolver/run_evolver.py): refine, evolve, equiangulate, average
// vertices, conjugate gradients; then print every facet with its bodies, and the bodies.
gogo := { g 10; r; g 20; u; V; r; g 30; u; V; r; g 30; u; V; U; g 200; u; V; g 200; r; g 100; u; V; g 300; };
gogo;
foreach facet ff do { printf "F %d %d", ff.frontbody, ff.backbody; foreach ff.vertex vv do printf " %.12g %.12g %.12g", vv.x, vv.y, vv.z; printf "\n" };
foreach body bb do printf "B %d %.12g %.12g\n", bb.id, bb.volume, bb.pressure;
q
q
