"""A factory-style ZED ``SN<serial>.conf`` text for tests (all resolutions, as the SDK writes it)."""

from ravencam.config import ZED_RESOLUTIONS


def eye_section(name: str, scale: float, dx: float) -> str:
    return (
        f"[{name}]\n"
        f"fx={700.5 * scale}\nfy={699.8 * scale}\ncx={(640.2 + dx) * scale}\ncy={358.9 * scale}\n"
        "k1=-0.1721\nk2=0.0253\np1=0.00041\np2=-0.00022\nk3=0\n\n"
    )


def zed_conf_text(baseline_mm: float = 63.0421, legacy_translation: bool = False) -> str:
    """A factory-style file: every resolution, the rotations per resolution, as the SDK writes it."""
    text = ""
    for res, (width, _) in ZED_RESOLUTIONS.items():
        scale = width / 1280
        text += eye_section(f"LEFT_CAM_{res}", scale, 0.0) + eye_section(f"RIGHT_CAM_{res}", scale, -7.5)
    text += f"[STEREO]\nBaseline={baseline_mm}\n"
    if legacy_translation:
        text += "TY=0.31\nTZ=-0.12\n"
    for i, res in enumerate(ZED_RESOLUTIONS):
        if not legacy_translation:
            text += f"TY_{res}={0.31 + i / 100}\nTZ_{res}={-0.12 - i / 100}\n"
        text += f"CV_{res}={0.0021 + i / 1000}\nRX_{res}={-0.0013}\nRZ_{res}={0.0007}\n"
    return text + "\n[MISC]\nSensor_ID=1\n"
