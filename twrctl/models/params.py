"""Physical parameters and presets of the plants (thesis Table 4.1, 6.2, 6.4).

Everything is SI. A preset is a plain dataclass instance; scenarios override
single fields with :func:`dataclasses.replace`.
"""
from __future__ import annotations

from dataclasses import dataclass, fields, replace


@dataclass(frozen=True)
class Motor:
    """A DC motor as the TWR model sees it (SI units)."""

    name: str
    Jm: float  # rotor inertia [kg m^2]
    Rm: float  # terminal resistance [ohm]
    Kb: float  # back-EMF constant [V s/rad]
    Kt: float  # torque constant [N m/A]
    vmax: float  # supply / saturation voltage [V]
    fm: float = 0.0022  # body-motor friction [N m s/rad]
    n: float = 1.0  # gear ratio
    body_mass_delta: float = 0.0  # added to the body mass M when fitted [kg]
    source: str = ""

    @classmethod
    def from_datasheet(
        cls,
        name: str,
        *,
        terminal_resistance_ohm: float,
        torque_constant_mNm_per_A: float,
        rotor_inertia_g_cm2: float,
        nominal_voltage_V: float,
        body_mass_delta_kg: float = 0.0,
        fm: float = 0.0022,
        n: float = 1.0,
        source: str = "",
    ) -> "Motor":
        """Build a motor from datasheet units (the one place they are converted).

        torque constant mNm/A -> N m/A; for a DC motor in SI Kb [V s/rad] = Kt [N m/A];
        rotor inertia g cm^2 -> kg m^2 (1 g cm^2 = 1e-7 kg m^2).
        """
        kt = torque_constant_mNm_per_A * 1e-3
        return cls(
            name=name,
            Jm=rotor_inertia_g_cm2 * 1e-7,
            Rm=terminal_resistance_ohm,
            Kb=kt,
            Kt=kt,
            vmax=nominal_voltage_V,
            fm=fm,
            n=n,
            body_mass_delta=body_mass_delta_kg,
            source=source,
        )


#: the EV3's battery [V]: the ev3-large motor's supply and saturation voltage (thesis
#: Table 4.1), the robot scenarios' battery and hard limit; the one literal of it in
#: twrctl/ (the robot's program, deploy/robot/, reads it from its config)
EV3_BATTERY_V = 8.3

MOTORS: dict[str, Motor] = {
    # Thesis Table 4.1 / Gyroboy_Nonlinear_Model_4s.m
    "ev3-large": Motor("ev3-large", Jm=1e-5, Rm=6.69, Kb=0.468, Kt=0.317, vmax=EV3_BATTERY_V,
                       source="thesis Table 4.1"),
    # MaxonDCmotor_Ec60flat_100W_48V.m (appendix A.5.4): Rm = 1.1 in the code (table: 1.11)
    "maxon-ec60-48v": Motor("maxon-ec60-48v", Jm=8.35e-5, Rm=1.1, Kb=0.113, Kt=0.113,
                            vmax=48.0, body_mass_delta=0.55,
                            source="thesis appendix A.5.4 (code values)"),
    # Table 6.2, Maxon EC 32 flat 15 W, rotor inertia 35 g cm^2; the thesis assumes the
    # robot's mass unchanged for these (section 6.5.2).
    "maxon-ec32-12v": Motor.from_datasheet("maxon-ec32-12v", terminal_resistance_ohm=3.51,
                                           torque_constant_mNm_per_A=24.1,
                                           rotor_inertia_g_cm2=35, nominal_voltage_V=12,
                                           source="thesis Table 6.2"),
    "maxon-ec32-24v": Motor.from_datasheet("maxon-ec32-24v", terminal_resistance_ohm=13.8,
                                           torque_constant_mNm_per_A=49.0,
                                           rotor_inertia_g_cm2=35, nominal_voltage_V=24,
                                           source="thesis Table 6.2"),
    "maxon-ec32-48v": Motor.from_datasheet("maxon-ec32-48v", terminal_resistance_ohm=53.1,
                                           torque_constant_mNm_per_A=92.8,
                                           rotor_inertia_g_cm2=35, nominal_voltage_V=48,
                                           source="thesis Table 6.2"),
}


@dataclass(frozen=True)
class TWRParams:
    """Two-wheeled robot body and wheels (thesis Table 4.1, EV3 Gyroboy)."""

    g: float = 9.81  # gravity [m/s^2]
    m: float = 0.05  # wheel mass [kg]
    R: float = 0.027  # wheel radius [m]
    W: float = 0.105  # body width [m]
    D: float = 0.1  # body depth [m]
    M: float = 0.64  # body mass [kg]
    H: float = 0.21  # body height [m]
    fw: float = 0.0  # wheel-floor friction [N m s/rad]
    Jw: float | None = None  # wheel inertia; None -> m R^2 / 2
    L: float | None = None  # axle to centre of mass; None -> H / 2
    Jpsi: float | None = None  # body pitch inertia; None -> M L^2 / 3

    def resolved(self) -> "TWRParams":
        """Fill the derived inertias (eq. Table 4.1 definitions)."""
        L = self.H / 2 if self.L is None else self.L
        return replace(
            self,
            Jw=self.m * self.R**2 / 2 if self.Jw is None else self.Jw,
            L=L,
            Jpsi=self.M * L**2 / 3 if self.Jpsi is None else self.Jpsi,
        )


@dataclass(frozen=True)
class CartPoleParams:
    """Inverted pendulum on a cart (thesis 4.2.1, appendix A.5.3)."""

    m1: float = 2.0  # cart mass [kg]
    m2: float = 0.1  # pendulum mass [kg]
    r: float = 0.5  # rod length [m]
    g: float = 9.8  # gravity [m/s^2]


TWR_PRESETS: dict[str, TWRParams] = {"ev3": TWRParams()}
CARTPOLE_PRESETS: dict[str, CartPoleParams] = {"thesis": CartPoleParams()}


def field_names(cls) -> list[str]:
    return [f.name for f in fields(cls)]

