"""rrr_common.handoff: samples between the nodes of one process, each exactly once.

The Handoff is ROS-free (it wraps whatever ``publish`` a publisher has); here the
"DDS" is a list per subscription that the fake publisher appends to, and the test
plays the fast loop: deliver the queue, take the DDS copies through ``is_copy``."""
from __future__ import annotations

from rrr_common.handoff import AWAITED_MAX, LAG_MAX, STALL_MAX, Handoff, enabled


class Sub:
    def __init__(self, topic, raw=True):
        self.topic_name, self.raw, self.got, self.dds = topic, raw, [], []

    def callback(self, data):
        self.got.append(data)


class Pub:
    def __init__(self, topic, readers):
        self.topic_name, self.readers, self.sent = topic, readers, []

    def publish(self, msg):  # "DDS": every reader of the topic gets a copy
        self.sent.append(msg)
        for r in self.readers:
            r.dds.append(msg)


class FakeNode:
    def __init__(self, name, publishers=(), hot=()):
        self.name, self.publishers, self.hot_subscriptions = name, list(publishers), list(hot)

    def get_name(self):
        return self.name


def loop(h, subs):
    """What the fast loop does: deliver the queue, then take every DDS copy."""
    while (item := h.take(0.0)) is not None:
        s, data = item
        s.callback(data)
    for s in subs:
        while s.dds:
            data = s.dds.pop(0)
            if not h.is_copy(s, data):
                s.callback(data)


def graph(raw=True):
    js = Sub("/ns/joint_states", raw=raw)
    other = Sub("/ns/e", raw=raw)
    pub = Pub("/ns/joint_states", [js])
    plant = FakeNode("plant", [pub, Pub("/ns/e", [other])])
    ctrl = FakeNode("controller", [], [js, other])
    return plant, ctrl, pub, js


def test_each_sample_reaches_the_local_subscriber_once_and_dds_still_gets_it():
    plant, ctrl, pub, js = graph()
    h = Handoff([plant, ctrl], ctrl.hot_subscriptions)
    assert h and h.edges == [("plant", "/ns/joint_states", "controller"),
                             ("plant", "/ns/e", "controller")]
    assert "plant /ns/joint_states -> controller" in h.describe()
    samples = [bytes([k]) * 8 for k in range(50)]
    for b in samples:
        pub.publish(b)
        loop(h, [js])
    assert js.got == samples
    assert pub.sent == samples   # every sample still went to DDS (other processes, bag)
    assert h.dropped[id(js)] == 50 and h.lost[id(js)] == 0


def test_a_copy_taken_before_the_queue_is_delivered_counts_once():
    plant, ctrl, pub, js = graph()
    h = Handoff([plant, ctrl], ctrl.hot_subscriptions)
    pub.publish(b"a")
    pub.publish(b"b")
    # another callback of the same round takes the DDS copies first
    assert h.is_copy(js, js.dds.pop(0)) and h.is_copy(js, js.dds.pop(0))
    loop(h, [js])
    assert js.got == [b"a", b"b"]


def test_a_foreign_duplicate_reaches_the_node_and_a_new_sample_too():
    plant, ctrl, pub, js = graph()
    h = Handoff([plant, ctrl], ctrl.hot_subscriptions)
    pub.publish(b"k5")
    loop(h, [js])
    js.dds += [b"k5", b"k6-foreign"]   # another process: a duplicate, then a new one
    loop(h, [js])
    assert js.got == [b"k5", b"k5", b"k6-foreign"]


def test_foreign_bytes_before_the_copy_take_its_place():
    plant, ctrl, pub, js = graph()
    h = Handoff([plant, ctrl], ctrl.hot_subscriptions)
    pub.publish(b"k5")
    js.dds.insert(0, b"k5")           # the same bytes from elsewhere arrive first
    loop(h, [js])
    assert js.got == [b"k5", b"k5"]   # seen twice either way (the node rejects one)


def test_copies_that_never_come_are_forgotten_and_the_rest_still_match():
    plant, ctrl, pub, js = graph()
    h = Handoff([plant, ctrl], ctrl.hot_subscriptions)
    for k in range(10):
        pub.publish(b"x%d" % k)
    while (item := h.take(0.0)) is not None:
        item[0].callback(item[1])
    del js.dds[:7]                     # a KEEP_LAST history overwrote the oldest seven
    loop(h, [js])
    assert js.got == [b"x%d" % k for k in range(10)]
    assert h.dropped[id(js)] == 3 and h.lost[id(js)] == 7
    assert not h.awaited[id(js)][0]


def test_awaited_is_bounded():
    plant, ctrl, pub, js = graph()
    h = Handoff([plant, ctrl], ctrl.hot_subscriptions)
    for k in range(AWAITED_MAX + 10):
        pub.publish(b"%d" % k)
    assert len(h.awaited[id(js)][0]) == AWAITED_MAX


def test_message_objects_and_non_raw_subscriptions_go_through_dds_only():
    plant, ctrl, pub, js = graph()
    h = Handoff([plant, ctrl], ctrl.hot_subscriptions)
    msg = object()
    pub.publish(msg)
    assert not h.queue and pub.sent == [msg]
    plant, ctrl, pub, js = graph(raw=False)
    h = Handoff([plant, ctrl], ctrl.hot_subscriptions)
    assert not h and h.edges == []


def test_restore_unwraps_the_publishers():
    plant, ctrl, pub, js = graph()
    h = Handoff([plant, ctrl], ctrl.hot_subscriptions)
    assert "publish" in vars(pub)
    h.restore()
    assert "publish" not in vars(pub)
    pub.publish(b"z")
    assert not h.queue and js.dds == [b"z"]


def test_two_local_publishers_on_one_topic_keep_their_own_order():
    js = Sub("/t")
    a, b = Pub("/t", [js]), Pub("/t", [js])
    h = Handoff([FakeNode("a", [a]), FakeNode("b", [b]), FakeNode("c", [], [js])], [js])
    a.publish(b"a1")
    b.publish(b"b1")
    a.publish(b"a2")
    js.dds[:] = [b"b1", b"a1", b"a2"]   # DDS keeps each writer's order, not across them
    loop(h, [js])
    assert js.got == [b"a1", b"b1", b"a2"]
    assert h.dropped[id(js)] == 3 and h.lost[id(js)] == 0


def test_on_where_a_node_asks_unless_the_environment_says_otherwise():
    asks, plain = FakeNode("plant"), FakeNode("controller")
    asks.local_handoff = True
    assert enabled([plain, asks], {}) and not enabled([plain], {})
    assert not enabled([plain, asks], {"RRR_LOCAL_HANDOFF": "0"})
    assert not enabled([asks], {"RRR_LOCAL_HANDOFF": "off"})
    assert enabled([plain], {"RRR_LOCAL_HANDOFF": "1"})


def test_the_queue_waits_for_the_dds_copies_of_a_publisher_far_ahead():
    plant, ctrl, pub, js = graph()
    h = Handoff([plant, ctrl], ctrl.hot_subscriptions)
    sent = [b"s%d" % k for k in range(LAG_MAX + 10)]
    for b in sent:
        pub.publish(b)
    assert h.take(0.0) is None and h.held_since == 0.0       # more than LAG_MAX ahead
    assert h.take(0.5 * STALL_MAX) is None
    for _ in range(20):                                      # 20 copies come
        assert h.is_copy(js, js.dds.pop(0))
    loop(h, [js])                                            # now below: it goes on
    assert js.got == sent and h.held_since is None and h.forgotten == 0


def test_copies_that_stop_coming_are_given_up_after_stall_max():
    plant, ctrl, pub, js = graph()
    h = Handoff([plant, ctrl], ctrl.hot_subscriptions)
    for k in range(LAG_MAX + 10):
        pub.publish(b"s%d" % k)
    js.dds.clear()                                           # none will come
    assert h.take(1.0) is None
    item = h.take(1.0 + STALL_MAX)
    assert item == (js, b"s0")
    assert h.forgotten == LAG_MAX + 10 - LAG_MAX // 2 == h.lost[id(js)]
    loop(h, [js])
    assert len(js.got) == LAG_MAX + 9 and h.held_since is None
