"""``ove6d bench``: the clutter stress benchmark, several methods on the very same frames.

Seeded physical clutter scenes (``envs.scene``; unseen objects, LINEMOD camera at 0.5-1.2 m)
or a BOP dataset; every object at least 10 % visible is a target; optional depth noise and
mask degradation. Methods (:mod:`.methods`): OVE6D with the shipped weights, without and with
ICP; the same cascade with the non-learned histogram retrieval; Open3D FPFH + RANSAC + ICP;
the centroid (``t_init``) with the identity rotation + ICP. Metrics as BOP'19 defines them
(:mod:`.scoring`), overall and per visible-fraction bin, with times per target.

Writes ``results.json``, ``targets.csv``, ``recall_vs_visibility.png``, ``error_cdf.png``,
``overlay_*.png`` and, for a BOP dataset, one BOP results CSV per method into the output
folder (:mod:`.report`).

Modules: :mod:`.config` (``BenchConfig``), :mod:`.frames` (simulated and BOP frames),
:mod:`.methods`, :mod:`.scoring`, :mod:`.report`, :mod:`.run` (``run_bench``).
"""
