// The banner of a study's participant (prefevo study): their pseudonym and the time
// left, from /study/me.json. Once their trial has run its generations (or their time
// is up) it leaves for the page that says so: the completion code, or the redirect.
const banner = document.getElementById("study-banner");
const POLL_MS = 5000;

async function poll() {
  try {
    const response = await fetch("/study/me.json", {
      credentials: "same-origin",
      headers: { Accept: "application/json" },
    });
    if (!response.ok) return; // the page's own status line says what is wrong
    const me = await response.json();
    if (me.next) {
      window.location.assign(me.next);
      return;
    }
    const left =
      me.minutes_left === null ? "" : ` · ${Math.ceil(me.minutes_left)} minutes left`;
    banner.textContent = `Participant ${me.pseudonym}${left}`;
  } catch (error) {
    // the server is away: the page's own status line says so, and polls on
  }
}

poll();
setInterval(poll, POLL_MS);
