# Sourced by the project's commands: keep DDS discovery on this machine, on our own domain.
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-57}"
export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
export MPLBACKEND="${MPLBACKEND:-Agg}"
# The graph's Fast DDS profile (heartbeats, discovery; transports: docs/interfaces.md) for every process
# these commands start, the test and bench processes included (rrr_bringup.graph.ensure_env
# sets the same where this is not sourced); RRR_DDS_PROFILE=0 leaves Fast DDS's defaults.
if [ "${RRR_DDS_PROFILE:-1}" != "0" ] && [ -z "${FASTRTPS_DEFAULT_PROFILES_FILE:-}" ] \
        && [ -z "${FASTDDS_DEFAULT_PROFILES_FILE:-}" ]; then
    export FASTRTPS_DEFAULT_PROFILES_FILE="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)/src/rrr_bringup/rrr_bringup/config/fastdds.xml"
fi
