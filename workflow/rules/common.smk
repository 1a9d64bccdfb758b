# Configuration, validated once against workflow/schemas/config.schema.yaml before any job runs.
# The helpers live in stepedge.workflow, where they are unit-tested.
from stepedge.workflow import code_version, plan_or_exit

PLAN = plan_or_exit(config)


wildcard_constraints:
    shard=r"\d{5}",
