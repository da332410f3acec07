"""Typed configuration: one dataclass per component, presets, TOML files, dotted overrides.

Resolution order (later wins): dataclass defaults < ``--preset NAME`` < ``--config FILE`` <
``--set section.key=value``. Every field carries a one-line doc and, where it makes sense, a
range or a set of choices; anything that does not fit raises :class:`ConfigError` whose message
names the key. Nothing in the library reads a config file by itself: commands resolve a
:class:`Config` once and hand the parts to the components they build.

May import: ``planning.budget`` (the planner's cost, checked where a config is loaded).
"""

from worldplan.config.loader import (
    apply_table,
    config_from_toml,
    describe,
    first_difference,
    load_config,
    parse_override,
    preset_names,
    read_config_text,
    with_overrides,
)
from worldplan.config.schema import (
    PLANNERS,
    POLICY_NAMES,
    START_MODES,
    UNPRIVILEGED_POLICIES,
    BenchmarkConfig,
    BrownianConfig,
    CollectConfig,
    Config,
    ConfigError,
    EnsembleConfig,
    EnvConfig,
    ExecutorConfig,
    ExpertConfig,
    IterateConfig,
    MdrnnConfig,
    PlannerConfig,
    PlayConfig,
    PPOConfig,
    PriorConfig,
    ProbeConfig,
    TrainConfig,
    TuneConfig,
    VaeConfig,
    ValueConfig,
    param,
)

__all__ = [
    'BenchmarkConfig', 'BrownianConfig', 'CollectConfig', 'Config', 'ConfigError', 'EnsembleConfig', 'EnvConfig',
    'ExecutorConfig', 'ExpertConfig', 'IterateConfig', 'MdrnnConfig', 'PLANNERS', 'POLICY_NAMES',
    'PPOConfig', 'PlannerConfig', 'PlayConfig', 'PriorConfig', 'ProbeConfig', 'START_MODES', 'TrainConfig',
    'TuneConfig',
    'UNPRIVILEGED_POLICIES', 'VaeConfig', 'ValueConfig', 'apply_table', 'config_from_toml', 'describe',
    'first_difference', 'load_config', 'param', 'parse_override', 'preset_names', 'read_config_text',
    'with_overrides'
]
