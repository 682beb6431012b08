"""What the agent configs share: the on-policy base, the discount range, the message form."""

import dataclasses
import re

import pytest

from jaxvis.agents.ipg.config import IPGConfig
from jaxvis.agents.onpolicy import OnPolicyConfig
from jaxvis.agents.ppo.config import PPOConfig
from jaxvis.agents.sac.config import SACConfig
from jaxvis.networks import NetworkConfig
from jaxvis.replay.her import HERConfig
from jaxvis.validation import (
    check_bool,
    check_choice,
    check_field,
    check_int,
    is_int,
    is_real,
    reject,
)

ALL = (SACConfig, PPOConfig, IPGConfig)
SHARED = [f.name for f in dataclasses.fields(OnPolicyConfig)]


def float_fields(cls: type) -> list[str]:
    return [f.name for f in dataclasses.fields(cls) if f.type in ("float", "float | None")]


def test_ppo_and_ipg_share_the_on_policy_fields_in_order_with_one_default_each():
    for cls in (PPOConfig, IPGConfig):
        assert issubclass(cls, OnPolicyConfig)
        names = [f.name for f in dataclasses.fields(cls)]
        assert names[: len(SHARED)] == SHARED  # the subclass fields come after
    ppo, ipg = PPOConfig(), IPGConfig()
    for name in SHARED[1:]:
        assert getattr(ppo, name) == getattr(ipg, name), name
        assert name not in PPOConfig.__dict__ and name not in IPGConfig.__dict__  # not redefined
    assert ppo.network.heads == ("actor", "baseline")
    assert ipg.network.heads == ("actor", "critic", "baseline") and ipg.network.num_q == 1
    assert "season_steps" not in SHARED  # RunConfig's; the update reads T * E from the rollout


def test_required_heads_is_a_class_attribute_not_a_field():
    for cls in (PPOConfig, IPGConfig):
        assert "required_heads" not in {f.name for f in dataclasses.fields(cls)}
    with pytest.raises(ValueError, match=r"IPGConfig.network.heads=\('actor', 'baseline'\)"):
        IPGConfig(network=NetworkConfig(heads=("actor", "baseline"), num_q=1))
    PPOConfig(network=NetworkConfig(heads=("actor", "critic", "baseline")))  # extra heads: fine


@pytest.mark.parametrize("cls", [PPOConfig, IPGConfig])
def test_paper_table_returns_the_subclass(cls):
    paper = cls.paper_table(num_epochs=3)
    assert type(paper) is cls
    assert (paper.gamma, paper.learning_rate, paper.num_epochs) == (0.995, 0.002, 3)


@pytest.mark.parametrize("cls", ALL)
@pytest.mark.parametrize("gamma", [0.0, 1.0, -0.5, 1.5, float("nan"), True])
def test_gamma_is_in_the_open_unit_interval_for_every_agent(cls, gamma):
    match = rf"{cls.__name__}\.gamma={re.escape(repr(gamma))} is not allowed; allowed: a float "
    with pytest.raises(ValueError, match=match + r"in \(0, 1\)"):
        cls(gamma=gamma)


@pytest.mark.parametrize("cls", ALL)
def test_gamma_accepts_the_inside_of_the_interval(cls):
    for gamma in (1e-3, 0.5, 0.999, 1 - 1e-9):
        assert cls(gamma=gamma).gamma == gamma


@pytest.mark.parametrize(
    ("cls", "name"), [(cls, name) for cls in ALL for name in float_fields(cls)]
)
def test_a_string_for_a_float_field_raises_value_error_naming_it(cls, name):
    assert len(float_fields(cls)) >= 5
    with pytest.raises(ValueError, match=rf"^{cls.__name__}\.{name}='0\.5' is not allowed; "):
        cls(**{name: "0.5"})


@pytest.mark.parametrize("cls", ALL)
def test_a_bool_for_a_bool_field_only(cls):
    names = [f.name for f in dataclasses.fields(cls) if f.type == "bool"]
    assert names
    for name in names:
        with pytest.raises(ValueError, match=rf"{cls.__name__}\.{name}=1 .*True or False"):
            cls(**{name: 1})


def test_the_validation_helpers():
    with pytest.raises(ValueError) as info:
        reject("Owner", "name", "v", "this")
    assert str(info.value) == "Owner.name='v' is not allowed; allowed: this"
    check_field("Owner", "name", 1, True, "anything")
    with pytest.raises(ValueError, match=r"^Owner\.n=0 is not allowed; allowed: int >= 1$"):
        check_int("Owner", "n", 0, 1)
    with pytest.raises(ValueError, match=r"^Owner\.n=True is not allowed; allowed: int >= 0$"):
        check_int("Owner", "n", True, 0)
    with pytest.raises(ValueError, match=r"^Owner\.c='z' is not allowed; allowed: one of \('a',"):
        check_choice("Owner", "c", "z", ("a", "b"))
    with pytest.raises(ValueError, match=r"^Owner\.b=0 is not allowed; allowed: True or False$"):
        check_bool("Owner", "b", 0)
    check_bool("Owner", "b", False)
    assert is_int(3) and not is_int(True) and not is_int(3.0)
    assert is_real(3) and is_real(0.5) and not is_real(False) and not is_real("0.5")


@pytest.mark.parametrize(
    ("build", "message"),
    [
        (lambda: NetworkConfig(norm="x"), "NetworkConfig.norm='x' is not allowed; allowed: one of"),
        (lambda: NetworkConfig(num_q=0), "NetworkConfig.num_q=0 is not allowed; allowed: int >= 1"),
        (lambda: NetworkConfig(action_bound="1"), "NetworkConfig.action_bound='1' is not allowed"),
        (lambda: HERConfig(strategy="x"), "HERConfig.strategy='x' is not allowed; allowed: ("),
        (lambda: SACConfig(schedule="x"), "SACConfig.schedule='x' is not allowed; allowed: one of"),
        (lambda: SACConfig(batch_size=0), "SACConfig.batch_size=0 is not allowed; allowed: int >="),
    ],
)
def test_every_config_uses_the_one_message_form(build, message):
    with pytest.raises(ValueError) as info:
        build()
    assert str(info.value).startswith(message)
