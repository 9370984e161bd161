"""The cell's fault codes: stable strings (journal, logs) and stable numbers (Modbus register 6).

The string code is the truth; the number is how a PLC reads it. Codes from
other boundaries (camera, segmenter, planner, MCU link) that are not listed
map to their family's number by prefix, so a new code never reads as 0 ("no
fault"). docs/FAULTS.md lists this table (tests/test_faults_doc.py).
"""

from __future__ import annotations

from edge.errors import EdgeError

# Every MCU boots latched: outside a cycle this is the wait for the operator's first reset, not a fault
BOOT_LATCH = "mcu_fault_reset"

# code -> (number, what the operator reads)
FAULTS: dict[str, tuple[int, str]] = {
    "estop": (1, "e-stop pressed (or its circuit broken)"),
    "guard_open": (2, "guard opened while the cell was working"),
    "fixture_not_clamped": (3, "start pressed but the fixture did not report clamped in time"),
    "fixture_released": (4, "the fixture released during the cycle"),
    "push_rod_timeout": (5, "the push rod did not reach its limit switch in time"),
    "push_rod_not_retracted": (6, "the push rod was off its retracted switch when the fixture check ended"),
    "push_rod_moved": (7, "the push rod left its retracted switch during the cycle"),
    "modbus_lost": (10, "no answer from the I/O device over Modbus TCP"),
    "modbus_refused": (11, "the I/O device refused a request (check the I/O map)"),
    "modbus_heartbeat": (12, "the I/O device's heartbeat stopped"),
    "camera_failed": (20, "the camera failed to capture"),
    "segment_failed": (30, "segmentation failed"),
    "truth_missing": (31, "segmenter.source = truth but the bundle has no truth masks"),
    "model_missing": (32, "the segmentation model file is missing"),
    "model_hash_mismatch": (33, "the segmentation model file is not the expected one"),
    "model_invalid": (34, "the segmentation model cannot be loaded"),
    "segmentation_unsure": (35, "the segmentation model is unsure of the ribs or spine: nothing planned"),
    "plan_failed": (40, "the cut plan failed"),
    "region_missing": (41, "implausible carcass: body, ribs or spine missing"),
    "region_too_small": (42, "implausible carcass: ribs or spine too small"),
    "region_outside_body": (43, "implausible carcass: ribs or spine outside the body"),
    "no_notch": (44, "implausible carcass: no hind-leg notch"),
    "degenerate_geometry": (45, "implausible carcass: degenerate geometry"),
    "depth_invalid": (46, "too much invalid depth along a curve"),
    "mask_shape_mismatch": (47, "masks of different sizes"),
    "carcass_across_table": (48, "implausible carcass: lying across the table, not along it"),
    "motion_failed": (50, "the motion job failed a check (the number of every motion_ code without one of its own)"),
    "motion_soft_limit": (51, "the motion job leaves the axes' soft limits"),
    "motion_feed_limit": (52, "the motion job exceeds a feed limit"),
    "motion_below_table": (53, "the motion job goes below the table clearance"),
    "motion_safe_height": (54, "the carcass is too tall for the safe height"),
    "motion_curve_too_short": (55, "a curve is too short to cut"),
    "motion_not_finite": (56, "the plan has non-finite coordinates"),
    "motion_unsafe_travel": (57, "the motion job travels below the safe height with the saw off"),
    "motion_too_many_segments": (58, "the motion job is too long"),
    "motion_curve_missing": (59, "the plan lacks a curve"),
    "mcu_failed": (60, "motion controller fault"),
    "mcu_reset": (61, "the motion controller reset during the cycle"),
    "link_lost": (62, "the serial link to the motion controller was lost"),
    "link_timeout": (63, "the motion controller stopped answering"),
    "job_rejected": (64, "the link refused the motion job"),
    "mcu_open_failed": (65, "cannot open the motion controller"),
    "mcu_incomplete": (66, "the motion controller finished the job without executing every segment"),
    "mcu_busy": (67, "the motion controller is still busy"),
    "handshake_failed": (68, "no handshake with the motion controller"),
    "mcu_running": (69, "the motion controller was found running a job the journal never sent (it got STOP)"),
    "cut_stalled": (70, "the motion controller stopped short of the job's end, or the cut ran past its deadline"),
    "reset_timeout": (71, "the motion controller did not finish the reset in time"),
    "unfinished_cycle": (80, "a cycle was interrupted while cutting (crash or power loss): check the table"),
    "capture_plan_timeout": (81, "capture and planning took too long"),
    "journal_failed": (82, "the cycle journal cannot be written (disk full or failing): start refused"),
    "disk_low": (83, "too little free space for the journal and the bundles"),
    "state_dir_unwritable": (84, "the state directory cannot be written by the daemon's user"),
    "unreset_fault": (85, "the daemon stopped while the cell was in fault, and no reset followed: check the table"),
    "internal_error": (99, "internal error"),
}
# First match wins: "depth_all_invalid" (camera) before "depth_" (planner).
FAMILIES = (("modbus_", 10), ("camera_", 20), ("capture_", 20), ("frame_", 20), ("depth_all", 20), ("color_", 20),
            ("bundle_", 20), ("handeye_", 20), ("replay_", 20), ("segment", 30), ("model_", 30), ("image_", 30),
            ("inference_", 30), ("region_", 40), ("plan", 40), ("depth_", 40), ("motion_", 50), ("mcu_", 60),
            ("link_", 60), ("job_", 60), ("version_", 60), ("axis_", 60), ("clear_", 60), ("not_open", 60),
            ("cut_", 70), ("journal_", 82), ("disk_", 83))


def fault_number(code: str | None) -> int:
    if not code:
        return 0
    if code in FAULTS:
        return FAULTS[code][0]
    for prefix, number in FAMILIES:
        if code.startswith(prefix):
            return number
    return FAULTS["internal_error"][0]


class CellFault(EdgeError):
    """A fault the cell itself detects (interlocks, push rod, fixture, timeouts)."""

    def __init__(self, code: str, message: str | None = None):
        super().__init__(code, message or FAULTS.get(code, (0, code))[1])
