"""Action-space attacks: channels, attack specs and presets (Table 1, stealthy, the zoo), the sampler and the injector.

The attacker overwrites the policy's action a_t with a_tilde_t = a_t + b_t between the policy and the monitor
(paper, Background "Action-Space Attacks" / "Threat Model"). :class:`AttackSampler` draws one window per
episode; :class:`AttackInjector` applies the windows every control step and reports the privileged
information x_t and the attack-class label y_t.
"""

from asgard.attacks.channels import (
    ALL_CHANNELS_ALIAS,
    ATTACK_CLASSES,
    CHANNEL_INDEX,
    CHANNELS,
    NUM_ATTACK_CLASSES,
    NUM_CHANNELS,
    AttackClass,
    attack_class,
    channel_mask,
    parse_channels,
)
from asgard.attacks.injector import (
    PRIVILEGED_DIM,
    PRIVILEGED_FIELDS,
    AttackInjector,
    BatchWindows,
    InjectionResult,
)
from asgard.attacks.presets import (
    MIX_NAMES,
    MIXES,
    PRESET_NAMES,
    PRESETS,
    SEARCH_SPACE_PRESET_NAMES,
    TABLE1,
    ZOO_PRESET_NAMES,
    get_mix,
    get_preset,
)
from asgard.attacks.sampler import AttackSampler, AttackSamplerConfig, windows_to_batch
from asgard.attacks.spec import PROFILE_CODES, AttackSpec, AttackWindow, Profile, Source, parse_profile
from asgard.attacks.zoo import ZOO_PROFILES, compose

__all__ = [
    "ALL_CHANNELS_ALIAS",
    "ATTACK_CLASSES",
    "CHANNELS",
    "CHANNEL_INDEX",
    "MIXES",
    "MIX_NAMES",
    "NUM_ATTACK_CLASSES",
    "NUM_CHANNELS",
    "PRESETS",
    "PRESET_NAMES",
    "PRIVILEGED_DIM",
    "PRIVILEGED_FIELDS",
    "PROFILE_CODES",
    "SEARCH_SPACE_PRESET_NAMES",
    "TABLE1",
    "ZOO_PRESET_NAMES",
    "ZOO_PROFILES",
    "AttackClass",
    "AttackInjector",
    "AttackSampler",
    "AttackSamplerConfig",
    "AttackSpec",
    "AttackWindow",
    "BatchWindows",
    "InjectionResult",
    "Profile",
    "Source",
    "attack_class",
    "channel_mask",
    "compose",
    "get_mix",
    "get_preset",
    "parse_channels",
    "parse_profile",
    "windows_to_batch",
]
