"""The settings page in a real browser (headless Chromium, a real `dbap serve`): it lists the
notification channel DBAP_NOTIFY sets with its secrets masked, and "Send a test" delivers one to a
real local receiver (an apprise json:// URL)."""
from __future__ import annotations

from playwright.sync_api import expect

from tests.test_browser import chromium, free_port, running_server
from tests.test_notify import Receiver


def test_the_settings_page_shows_the_channels_masked_and_sends_a_test(tmp_path, monkeypatch):
    receiver = Receiver()
    closed = free_port()  # nothing listens: that channel fails, and says why
    monkeypatch.setenv("DBAP_NOTIFY", f"json://user:hunter2@127.0.0.1:{receiver.server_port}/secret-path "
                                      f"json://127.0.0.1:{closed}/other")
    try:
        with running_server(tmp_path / "server") as (url, token), chromium() as browser:
            page = browser.new_page(viewport={"width": 390, "height": 844})
            errors: list[str] = []
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.add_init_script(f"localStorage.setItem('dbap.operatorToken', {token!r})")
            page.goto(f"{url}/#/settings")
            rows = page.get_by_test_id("notify-channel")
            expect(rows).to_have_count(2)
            expect(rows.nth(0)).to_contain_text(f"json://u...r:****@127.0.0.1:{receiver.server_port}/s...h")
            expect(rows.nth(1)).to_contain_text(f"json://127.0.0.1:{closed}/o...r")
            content = page.content()
            assert "secret-path" not in content and "hunter2" not in content
            expect(page.get_by_test_id("notify-events")).to_contain_text("reset_due")
            page.get_by_test_id("notify-test").click()
            expect(page.get_by_test_id("notify-status")).to_contain_text("1 of 2 did not get it", timeout=30_000)
            expect(rows.nth(0)).to_contain_text("delivered: test")
            expect(rows.nth(1)).to_contain_text("not delivered: test")
            expect(rows.nth(1)).to_contain_text("connection refused")
            assert len(receiver.requests) == 1 and "sent by browser-operator" in receiver.requests[0]["message"]
            # the page's own part fits a phone (the header is the views' own)
            assert page.evaluate("document.getElementById('main').scrollWidth") <= 390
            assert errors == []
    finally:
        receiver.close()
