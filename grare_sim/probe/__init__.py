"""``grare-sim probe``: analytic labels checked against physics.

For sampled candidates of offline frames (the frames ``grare-sim eval`` scores), the frame's
physics state is restored, the grasp is executed with the closed loop's own IK and controller
(:class:`grare_sim.loop.PickLoop`'s IK and :func:`grare_sim.loop.grasp_and_lift`: pre-grasp IK,
pre-shaped jaws, guarded straight approach, close, lift ``LoopConfig.lift_height``) and held ``HOLD_SECONDS``;
success = the jaws still hold an object.
No transfer or release. The robot starts at the pre-grasp pose (placed there, as the frames place
the arm at the observation pose): the planned transit to it is not part of a grasp's outcome.

Sample of a frame (seeded, "census + stratified"):

* every candidate among the first ``top_k`` of the AP ranking (NMS, 10 per object, by score) of
  each order (detector, GraRe, random, oracle under each label mode) is probed, so each order's
  physics AP over its first ``top_k`` ranks is exact, not estimated;
* of the remaining candidates, ``per_frame`` more are drawn without replacement, stratified by the
  joint (graspnet, pad) label class (mu level, "no finite mu", collision, empty), allocated evenly
  over the non-empty strata (so rare mu levels are represented). Each record carries its weight
  (1 for the census, stratum size / drawn for the rest): calibration tables and AUC are
  Horvitz-Thompson estimates for all of the frame's candidates, not for the biased census.

Results are one JSON line per probed grasp keyed by (suite, frame, candidate), after one config
line and one line per frame (its orders' rankings, the sample's weights and the sampled grasps'
world poses, which a resume executes as recorded); a killed run resumes where it stopped and
prints the same table.

Modules: :mod:`.physics` (:class:`GraspProbe`), :mod:`.sample` (label classes, the frame
sample), :mod:`.run` (the result file and the run), :mod:`.tables` (statistics and their text),
:mod:`.command` (the ``probe`` subcommand).
"""

from grare_sim.probe.command import add_parser, cmd_probe
from grare_sim.probe.physics import HOLD_SECONDS, OUTCOMES, GraspProbe
from grare_sim.probe.run import probe_config, read_results, run_probe
from grare_sim.probe.sample import LABEL_CLASSES, PROBE_ORDERS, frame_sample, label_class, label_score, probe_frames
from grare_sim.probe.tables import AUC_BOOTSTRAP, format_summary, selection, summarise, weighted_auc

__all__ = ["AUC_BOOTSTRAP", "HOLD_SECONDS", "LABEL_CLASSES", "OUTCOMES", "PROBE_ORDERS", "GraspProbe", "add_parser",
           "cmd_probe", "format_summary", "frame_sample", "label_class", "label_score", "probe_config",
           "probe_frames", "read_results", "run_probe", "selection", "summarise", "weighted_auc"]
