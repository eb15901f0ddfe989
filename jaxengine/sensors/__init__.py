"""Sensor models: toothed wheel, decoding, encoder, pressure transducer, resampling."""

from ._pattern import WheelPattern as WheelPattern, wheel_pattern as wheel_pattern
from ._synthetic import (
    exact_edge_times as exact_edge_times,
    synthetic_result as synthetic_result,
    SyntheticResult as SyntheticResult,
)
from ._toothed_wheel import (
    tooth_edges as tooth_edges,
    ToothedWheel as ToothedWheel,
    ToothEdges as ToothEdges,
    toothed_wheel as toothed_wheel,
    ToothTimes as ToothTimes,
)
from ._decode import decode_wheel as decode_wheel, WheelDecoding as WheelDecoding
from ._resample import resample_to_time as resample_to_time, UniformSignal as UniformSignal
from ._upsample import upsample_speed as upsample_speed
from ._pitch_errors import learn_pitch_errors as learn_pitch_errors, PitchErrors as PitchErrors
from ._cam import (
    cam_sensor as cam_sensor,
    CamTimes as CamTimes,
    CamWheel as CamWheel,
    engine_phase as engine_phase,
    EnginePhase as EnginePhase,
)
from ._encoder import (
    encoder_times as encoder_times,
    EncoderSignal as EncoderSignal,
    EncoderTimes as EncoderTimes,
    optical_encoder as optical_encoder,
)
from ._transducer import (
    AngleSignal as AngleSignal,
    pressure_transducer as pressure_transducer,
    PressureTransducer as PressureTransducer,
)
