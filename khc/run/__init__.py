"""Task requests: hierarchical policies, environments, episodes and their metrics."""

#: The belief at the goal a run must reach before it may end (docs/run.md, "Arriving"). Here,
#: not in ``policy``, so that the CLI can show it without importing numpy.
CONFIDENCE = 0.95
#: HP's abstract actions end once their target holds more than this share of their level's
#: belief
#: (docs/run.md, "Executing a policy"; ``khc run --abstract-arrival``)
ABSTRACT_ARRIVAL = 0.5
#: seconds to wait for each reply of an external environment (``khc run --env-timeout``;
#: :mod:`khc.run.env`, which the command line imports only when it runs)
REPLY_TIMEOUT = 30.0

#: Why an episode is unsuccessful (docs/run.md, "Why a run fails"): every unsuccessful episode
#: counts under exactly one of these in ``failures`` (``khc run --format json``), and its trace
#: (``--trace``) ends with it.
ARRIVED_ELSEWHERE = "arrived_elsewhere"
STEP_BOUND = "step_bound"
BOUNCING = "bouncing"
NO_PATH = "no_path"
FAILURES = {
    ARRIVED_ELSEWHERE: "the run declared arrival, but the robot is not at the goal",
    STEP_BOUND: "the step bound was reached before arrival",
    BOUNCING: "control passed up and down between the policies too often without a concrete "
              "step",
    NO_PATH: "TLP: no path on the top level's neighbour graph from the building the robot "
             "believes it is in to the goal's",
}
