"""Browser sessions: trade the operator token for an HttpOnly cookie, and back."""

from __future__ import annotations

from typing import Literal

from fastapi import APIRouter, HTTPException, Request, Response, status
from pydantic import BaseModel, ConfigDict

from backend.auth import COOKIE, Reader, check
from simulation.params import Params, quantity

router = APIRouter(prefix="/api", tags=["session"])


class LoginBody(Params):
    """The operator token."""

    token: str = quantity(..., "", "Operator token", min_length=1, max_length=256)


class Session(BaseModel):
    """Who the caller is: ``operator`` (the token, or its cookie) or ``anonymous``."""

    model_config = ConfigDict(extra="forbid")

    role: Literal["operator", "anonymous"]


@router.post("/login")
def login(body: LoginBody, request: Request, response: Response) -> Session:
    """Check the token (wrong ones are throttled: 429) and set it as an HttpOnly, SameSite=Strict cookie."""
    if not check(request, body.token):
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, "wrong token")
    response.set_cookie(COOKIE, body.token, httponly=True, samesite="strict", max_age=7 * 24 * 3600)
    return Session(role="operator")


@router.post("/logout")
def logout(response: Response) -> Session:
    """Forget the cookie."""
    response.delete_cookie(COOKIE)
    return Session(role="anonymous")


@router.get("/session")
def whoami(who: Reader) -> Session:
    """``operator`` or ``anonymous``."""
    return Session(role="operator" if who == "operator" else "anonymous")
